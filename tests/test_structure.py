"""The shape of the code: data flows one way, one home per setting, short modules and functions."""
from __future__ import annotations

import ast
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Every module of the project, by layer: a module imports only modules of lower layers (and
# never one of its own layer or above). knot.py, the CLI, is the top.
LAYERS = [
    ["util", "topology", "sac", "rope_sim", "evidence"],
    ["knots", "mdp", "trajectory", "cluster"],
    ["pictures", "skills", "prior", "archive", "inverse"],
    ["skill_eval"],
    ["train"],
    ["rope_env", "planner"],
    ["evaluate", "bench", "display", "options", "sweeps.report"],
    ["sweeps.trial"],
    ["sweeps.runner"],
    ["knot"],
]
LAYER = {m: i for i, ms in enumerate(LAYERS) for m in ms}
# modules that import nothing of ours at all
STANDALONE = ("util", "topology", "sac", "rope_sim", "evidence")


def _path(module: str) -> Path:
    return ROOT / (module.replace(".", "/") + ".py")


def _our_imports(module: str) -> set:
    """The project modules `module` imports, at module level or inside functions."""
    tree = ast.parse(_path(module).read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return {n for n in names if n in LAYER}


def _project_modules() -> set:
    files = [p for p in ROOT.glob("*.py")] + [p for p in (ROOT / "sweeps").glob("*.py") if p.name != "__init__.py"]
    return {str(p.relative_to(ROOT).with_suffix("")).replace("/", ".") for p in files}


def test_every_module_has_a_layer_and_ships():
    import tomllib

    from cluster import CODE_MODULES

    assert _project_modules() == set(LAYER), "add a new module to LAYERS (and to the README's layout)"
    shipped = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["py-modules"]
    flat = {m for m in LAYER if "." not in m}
    assert set(shipped) == flat, "pyproject.toml's py-modules must list every top-level module"
    assert set(CODE_MODULES) == flat, "cluster.py's CODE_MODULES must list every top-level module"


def test_tie_needs_nothing_of_sweeps():
    """The planner (`knot tie`) and everything it imports, at any depth, is outside sweeps/."""
    seen, todo = set(), ["planner"]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += sorted(_our_imports(m))
    assert "cluster" in seen and not [m for m in seen if m.startswith("sweeps")], sorted(seen)


@pytest.mark.parametrize("module", sorted(LAYER))
def test_imports_go_down_only(module):
    up = {m for m in _our_imports(module) if LAYER[m] >= LAYER[module]}
    assert not up, f"{module} (layer {LAYER[module]}) imports {sorted(up)} from its own layer or above"
    if module in STANDALONE:
        assert not _our_imports(module), f"{module} must import nothing of ours"


def test_only_the_cli_imports_click():
    for module in LAYER:
        if module in ("knot", "options"):  # the CLI and its option types
            continue
        tree = ast.parse(_path(module).read_text())
        mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not {m for m in mods if m.split(".")[0] == "click"}, f"{module} imports click"


def test_skills_and_planner_do_not_import_gymnasium():
    code = ("import sys, mdp, skills, train, planner, evaluate, sweeps.runner; "
            "print('gymnasium' in sys.modules, 'click' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "False"]


def test_module_and_function_lengths():
    """No module above 850 lines; no function above 80 unless the line above its def says why
    (a comment starting `# long:`)."""
    long = []
    for module in sorted(LAYER):
        lines = _path(module).read_text().splitlines()
        assert len(lines) <= 850, f"{module}.py has {len(lines)} lines"
        for node in ast.walk(ast.parse("\n".join(lines))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                first = min([node.lineno] + [d.lineno for d in node.decorator_list])
                n = node.end_lineno - node.lineno + 1
                if n > 80 and not lines[first - 2].strip().startswith("# long:"):
                    long.append(f"{module}.{node.name}: {n} lines")
    assert not long, long


def test_cli_defaults_are_the_dataclass_defaults():
    """`knot train`'s settings are generated from TrainConfig and SACConfig: same names, same defaults."""
    from click.testing import CliRunner

    import knot
    import sac
    import train

    ctx = knot.cli.make_context("knot", ["train", "--help"], resilient_parsing=True)
    cmd = knot.cli.get_command(ctx, "train")
    params = {p.name: p for p in cmd.get_params(ctx)}
    for cls in (train.TrainConfig, sac.SACConfig):
        for f in dataclasses.fields(cls):
            assert f.name in params, f"knot train has no option for {cls.__name__}.{f.name}"
            assert params[f.name].default == f.default, f"--{f.name}: {params[f.name].default!r} != {f.default!r}"
    # and a value given on the command line reaches the config
    r = CliRunner().invoke(knot.cli, ["train", "--hidden", "abc"])
    assert r.exit_code == 2 and "--hidden" in r.output


def test_no_citations_of_documents_outside_the_repository():
    bad = []
    files = [p for p in ROOT.glob("*.py")] + list((ROOT / "sweeps").glob("*")) + [ROOT / "README.md"]
    for p in files:
        if p.is_file():
            text = p.read_text()
            for needle in ("DESIGN §", "DESIGN.md", "reference/", "shared/"):
                if needle in text:
                    bad.append(f"{p.name}: {needle}")
    assert not bad, bad
