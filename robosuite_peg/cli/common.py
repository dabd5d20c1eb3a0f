"""What the commands share: argument types, the task/engine/config/logging options, the configs' defaults."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path


def config_default(cls, name: str):
    """The default of dataclass field ``name`` of ``cls`` (the CLI's defaults are the configs')."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory()


def json_object_arg(flag: str, text: str | None, what: str) -> dict | None:
    """A flag's JSON object (``None``: not given); not JSON, or not an object, is a clear error naming ``what``
    it should hold (e.g. ``"task kwargs, e.g. '{\"clearance\": 0.001}'"``). The configs check names and values."""
    if text is None:
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{flag} {text!r} is not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise ValueError(f"{flag} {text!r} must be a JSON object of {what}")
    return value


def task_kwargs_arg(args: argparse.Namespace) -> dict | None:
    """``--task-kwargs`` parsed (``None``: not given); the configs check the names and values."""
    return json_object_arg("--task-kwargs", getattr(args, "task_kwargs", None),
                           "task kwargs, e.g. '{\"clearance\": 0.001}'")


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def scenario_arg(text: str) -> str:
    from robosuite_peg.rl.evaluate import validate_scenario

    try:
        return validate_scenario(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def shape_arg(text: str) -> str:
    from robosuite_peg.models.shapes import validate_shape

    try:
        validate_shape(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_task_args(p: argparse.ArgumentParser, default: str | None, what: str) -> None:
    from robosuite_peg.environments.peg_in_hole import CONDITIONS
    from robosuite_peg.rl.config import TASK_KWARGS

    p.add_argument("--condition", choices=list(CONDITIONS), default=default,
                   help=f"task condition ({', '.join(CONDITIONS)}; default: {what})")
    p.add_argument("--task-kwargs", default=None, metavar="JSON",
                   help="explicit task kwargs on top of the condition, a JSON object, e.g. '{\"clearance\": 0.001}'; "
                        f"valid names: {', '.join(TASK_KWARGS)}")


def add_engine_args(p: argparse.ArgumentParser, shard_store: bool = False) -> None:
    """``--engine local|ray`` and ``--ray-address`` of the long commands (and the collector's ``--shard-store``)."""
    from robosuite_peg.engine import DEFAULT_ENGINE, ENGINES

    p.add_argument("--engine", choices=list(ENGINES), default=DEFAULT_ENGINE,
                   help="where the units of work run: local (this machine's processes) or ray (a Ray cluster, or an "
                        "embedded local Ray without --ray-address); the results do not depend on it")
    p.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                   help="the Ray cluster to use with --engine ray (HOST:PORT as `ray start --head` prints it, "
                        "ray://HOST:PORT, or auto; default: $RAY_ADDRESS, else an embedded local Ray)")
    if shard_store:
        from robosuite_peg.exploration.collector import SHARD_STORES

        p.add_argument("--shard-store", choices=SHARD_STORES, default=None,
                       help="who writes the shards: the workers, into --out (shared: one machine or shared storage) or "
                            "this process, from bytes the workers send back (driver: no shared filesystem needed); "
                            "default: shared on one machine, driver on a Ray cluster")


def add_config_args(p: argparse.ArgumentParser) -> None:
    """``--config FILE``, ``--set KEY=VALUE`` and ``--print-config`` of the long jobs (pipeline, study)."""
    p.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="settings on top of the preset: JSON, or YAML (.yaml/.yml); nested or dotted keys as --set's, "
                        "and optionally 'preset: NAME'")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="one setting on top of the preset and --config, a dotted key and a JSON/YAML value, e.g. "
                        "--set collect.samples=600 --set sac.learning_rate=1e-4 (repeatable; unknown keys list the valid ones)")
    p.add_argument("--print-config", action="store_true", help="print the resolved settings as JSON and exit")
    from robosuite_peg.rl.config import RECIPES

    p.add_argument("--recipe", choices=sorted(RECIPES), default=None,
                   help="the SAC training recipe of every run (--set sac.recipe=NAME; default: the preset's)")


def recipe_set(args: argparse.Namespace) -> list[str]:
    """``--set`` with ``--recipe`` appended as the last (winning) ``sac.recipe`` setting."""
    return [*args.set, *([f"sac.recipe={args.recipe}"] if args.recipe else [])]


def add_common_args(p: argparse.ArgumentParser, top: bool) -> None:
    """``--log-level`` and ``--verbose``, before or after the subcommand (a subcommand's value wins)."""
    from robosuite_peg.logging_utils import LOG_LEVELS

    default = "INFO" if top else argparse.SUPPRESS
    p.add_argument("--log-level", type=str.upper, choices=LOG_LEVELS, default=default,
                   help="threshold of the log lines on stderr (default INFO)")
    p.add_argument("--verbose", action="store_true", default=False if top else argparse.SUPPRESS,
                   help="DEBUG log lines and robosuite's import-time notices (macro file, robosuite_models, mink)")
