"""The training recipes of the shipped skills, one YAML file per level: `knot train --config
recipes/skills-C-level0.yaml` (or the bare name `skills-C-level0`) trains with it, and
`train.load_recipe` reads it for scripts."""
