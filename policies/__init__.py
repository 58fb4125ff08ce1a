"""The data knot ships (no code): the trained policies (`level*/`, `inverse.pt`, `MANIFEST.json`), the
skill-evaluation goal sets (`goals/`) and the published test sets (`testsets.json`). A package only so
that a wheel installs it beside the modules; see README.md in this folder."""
