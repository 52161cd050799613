"""Recipes: a training run written down as a file, so that anyone can run it again.

A recipe is a JSON object::

    {"name": "flocking-v1",
     "description": "what it trains and why (one paragraph)",
     "args": {"arch": "attention", "timesteps": 12000000, "overrides": {...},
              "mixture": [{"name": "...", "flocks": 2, "set": {...}}, ...], ...}}

whose ``args`` are :class:`~flockenv.training.common.TrainArgs` fields.  ``flockenv train
--recipe NAME`` reads ``training/recipes/NAME.json`` (installed with the package), ``flockenv
train --recipe FILE.json`` any file; what the command line gives besides (``--timesteps``,
``--seed``, ``--out``, ``--set``) replaces the recipe's value (``--set`` adds to its
overrides).  ``run.json`` records the arguments the run was made with and the recipe.
"""

from __future__ import annotations

from pathlib import Path

from flockenv.training.runfolder import read_json

__all__ = ["RECIPES", "PER_CALL", "recipe_names", "load_recipe"]

#: The folder of the recipes that come with the package.
RECIPES = Path(__file__).resolve().parent / "recipes"
#: Arguments a recipe does not set: they belong to a call (where, resume or not, a bar).
PER_CALL = ("out", "resume", "force", "trust", "progress", "recipe", "address")


def recipe_names() -> list:
    return sorted(p.stem for p in RECIPES.glob("*.json"))


def _path(spec: str) -> Path:
    p = Path(spec)
    if p.suffix == ".json" or p.exists():
        if not p.exists():
            raise ValueError(f"--recipe {spec}: no such file")
        return p
    if spec in recipe_names():
        return RECIPES / f"{spec}.json"
    raise ValueError(f"--recipe must be a recipe file (.json) or one of {recipe_names()} "
                     f"(got {spec!r})")


def load_recipe(spec: str, known=None) -> dict:
    """The recipe ``spec`` (a name of :data:`RECIPES` or a file), checked: a ValueError
    names the file and what is wrong (an argument outside ``known``, where given).  The
    values of the arguments are checked where they are used
    (:func:`flockenv.training.common.recipe_args`)."""
    path = _path(spec)
    recipe = read_json(path, "recipe")
    if not isinstance(recipe, dict) or not isinstance(recipe.get("args"), dict):
        raise ValueError(f"recipe {path} must be an object with an 'args' object")
    for key in ("name", "description"):
        if not isinstance(recipe.get(key, ""), str):
            raise ValueError(f"recipe {path}: {key} must be a string (got {recipe[key]!r})")
    known = set(recipe["args"]) if known is None else set(known) - set(PER_CALL)
    unknown = sorted(set(recipe["args"]) - known)
    if unknown:
        raise ValueError(f"recipe {path}: unknown argument(s) {unknown} (a recipe sets "
                         f"{sorted(known)})")
    return {"name": str(recipe.get("name", path.stem)), "path": str(path),
            "description": str(recipe.get("description", "")), "args": recipe["args"]}
