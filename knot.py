"""knot: the command line. Every command delegates to the module that owns the concept."""
from __future__ import annotations

import json
import sys

import click
from rich.console import Console

console = Console(stderr=True)


def emit_json(obj) -> None:
    """`--json`: one JSON object as the last line of stdout."""
    click.echo(json.dumps(obj, default=float))


def fail(msg: str, code: int = 2):
    """Bad input: a one-line error and a non-zero exit, never a traceback."""
    click.echo(f"error: {msg}", err=True)
    sys.exit(code)


def parse_duration(text: str) -> float:
    """`90s`, `10m`, `1h` or a bare number of seconds -> seconds."""
    t = str(text).strip().lower()
    mult = {"s": 1, "m": 60, "h": 3600}
    try:
        if t and t[-1] in mult:
            return float(t[:-1]) * mult[t[-1]]
        return float(t)
    except ValueError:
        raise click.BadParameter(f"bad duration {text!r}: use e.g. 90s, 10m or 1h")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def cli():
    """knot: teach a simulated robot to tie knots with TWISTED-RL skills."""


@cli.group()
def bench():
    """Benchmarks that print the DESIGN §10 figures."""


# ---- rope simulator commands (rope_sim.py) ----

# ---- topology commands (topology.py) ----

# ---- SAC commands (sac.py) ----

# ---- skills commands (skills.py) ----

# ---- planner commands (planner.py) ----

# ---- sweep commands (sweeps/) ----


def main():
    cli()


if __name__ == "__main__":
    main()
