"""Config files and ``--set key=value`` overrides on top of a preset's nested dataclasses.

Long jobs (``robosuite-peg pipeline`` and ``study``) take ``--config FILE`` (JSON, or
YAML with a ``.yaml``/``.yml`` suffix) and any number of ``--set KEY=VALUE`` on top of it. Keys are
dotted paths into the preset's config (``collect.samples``, ``collect.exploration.threshold``,
``sac.learning_rate``, ``sac_steps.privileged``, ``eval_episodes``); a file holds the same keys nested
(or dotted), and may name its base preset::

    # quick-small.yaml
    preset: quick
    collect: {samples: 600}
    sac: {total_steps: 5000, eval_freq: 0}
    eval_episodes: 10

``robosuite-peg pipeline --config quick-small.yaml --set sac.seed=1``. Values are JSON (``5000``,
``1e-4``, ``true``, ``null``, ``[0.6, 0.3, 0.1]``), else YAML, else the plain text; each is checked
against its field's type, then by the config's own validation. An unknown key names the valid ones.

This module is generic over frozen dataclasses (:func:`apply_overrides`); no defaults live here.
:func:`resolve` layers a preset, a file and ``--set`` for both long jobs.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

SPECIAL_KEYS = ("preset",)
"""Top-level keys of a config file that are not fields (the base preset's name)."""


def parse_value(text: str) -> Any:
    """A ``--set`` value: JSON, else YAML (when PyYAML is there), else the text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    try:
        import yaml
    except ModuleNotFoundError:  # pragma: no cover - pyyaml is a dependency
        return text
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    return text if value is None and text.strip() not in ("", "~", "null") else value


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """``["a.b=1", "c=x"]`` -> ``{"a.b": 1, "c": "x"}`` (a later key wins)."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. --set collect.samples=600")
        out[key] = parse_value(value)
    return out


def load_config_file(path: str | Path) -> dict[str, Any]:
    """A config file's mapping (JSON, or YAML for ``.yaml``/``.yml``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"--config {path}: cannot read it ({exc.strerror or exc})") from None
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"--config {path} is not valid YAML ({exc})") from None
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--config {path} is not valid JSON ({exc}); YAML files need a .yaml or .yml suffix") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"--config {path} must hold a mapping of config keys, not {type(data).__name__}")
    return data


def flatten(mapping: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> dotted keys (``{"a": {"b": 1}}`` -> ``{"a.b": 1}``). Every non-empty mapping is
    descended into, those under a dict field too: :func:`apply_overrides` puts such a dotted path back
    together inside the dict (``task_kwargs.hole_pose_range.xy``)."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def set_path(mapping: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    """``mapping`` with ``value`` at the dotted path (nested dicts made or copied as needed; the input is kept)."""
    out = dict(mapping)
    head, _, rest = dotted.partition(".")
    if rest:
        inner = out.get(head)
        out[head] = set_path(inner if isinstance(inner, dict) else {}, rest, value)
    else:
        out[head] = value
    return out


def _describe(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _coerce(key: str, value: Any, tp: Any) -> Any:
    """``value`` as field type ``tp`` (from JSON/YAML: lists become tuples, ints floats); else ValueError."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                return _coerce(key, value, option)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError(errors[0] if len(errors) == 1 else f"{key}={value!r}: expected {_describe(tp)}")
    if tp is Any:
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{key}={value!r}: expected a list ({_describe(tp)})")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{key}[{i}]", v, args[0]) for i, v in enumerate(value))
        if args and len(args) != len(value):
            raise ValueError(f"{key}={value!r}: expected {len(args)} values ({_describe(tp)})")
        return tuple(_coerce(f"{key}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args or [Any] * len(value), strict=True)))
    if tp is dict or origin is dict:
        if not isinstance(value, dict):
            raise ValueError(f"{key}={value!r}: expected a mapping")
        return dict(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{key}={value!r}: expected true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{key}={value!r}: expected an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{key}={value!r}: expected a number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{key}={value!r}: expected a string")
        return value
    if isinstance(tp, type) and not isinstance(value, tp):
        raise ValueError(f"{key}={value!r}: expected {_describe(tp)}")
    return value


def valid_keys(obj: Any, prefix: str = "") -> list[str]:
    """Every dotted key :func:`apply_overrides` accepts for ``obj`` (a dataclass instance)."""
    out = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out += valid_keys(value, f"{prefix}{f.name}.")
        else:
            out.append(f"{prefix}{f.name}")
    return out


def apply_overrides(obj: Any, overrides: dict[str, Any], where: str = "--set", prefix: str = "") -> Any:
    """``obj`` (a dataclass instance, nested ones included) with dotted-key ``overrides`` applied.

    A dotted key into a dict field (``sac_steps.privileged``, ``task_kwargs.hole_pose_range.xy``) sets
    that entry and keeps the others; a whole value for a dict field replaces it; a mapping given for a
    nested dataclass (``{"collect": {...}}``) is flattened first. Each level is rebuilt with
    :func:`dataclasses.replace` once, so the configs' own ``__post_init__`` checks run on the result.
    ``prefix`` is the dotted path of ``obj`` itself (for the messages).

    Raises:
        ValueError: an unknown key (the message lists the valid ones at that level), a value of the
            wrong type, or one the config's validation refuses.
    """
    hints = typing.get_type_hints(type(obj))
    fields = {f.name: f for f in dataclasses.fields(obj)}
    direct: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in flatten(overrides).items():
        head, _, rest = key.partition(".")
        if head not in fields:
            raise ValueError(f"{where}: unknown key {prefix + key!r}; valid keys"
                             f"{' of ' + prefix.rstrip('.') if prefix else ''}: {', '.join(valid_keys(obj, prefix))}")
        current = getattr(obj, head)
        if dataclasses.is_dataclass(current):
            if not rest:
                raise ValueError(f"{where}: {prefix + key!r} is a section; set its keys "
                                 f"({', '.join(valid_keys(current, prefix + head + '.'))})")
            nested.setdefault(head, {})[rest] = value
        elif rest:
            if current is None and dict in typing.get_args(hints[head]):
                current = {}  # an optional mapping that is off (``search``): a key into it turns it on
            if not isinstance(current, dict):
                raise ValueError(f"{where}: {prefix + head!r} is {_describe(hints[head])}, it has no key {rest!r}")
            direct[head] = set_path(direct.get(head, current), rest, value)
        else:
            try:
                direct[head] = _coerce(prefix + key, value, hints[head])
            except ValueError as exc:
                raise ValueError(f"{where}: {exc}") from None
    changes = dict(direct)
    for head, sub in nested.items():
        changes[head] = apply_overrides(getattr(obj, head), sub, where, prefix + head + ".")
    if not changes:
        return obj
    try:
        return dataclasses.replace(obj, **changes)
    except (TypeError, ValueError) as exc:  # the config's own validation
        raise ValueError(f"{where}: {prefix.rstrip('.') + ': ' if prefix else ''}{exc}") from None


def resolve(get_preset: Callable[[str], Any], preset: str | None = None, config_file: str | Path | None = None,
            sets: list[str] | None = None, *, presets: Iterable[str] = (), aside: Iterable[str] = ()) -> tuple[Any, dict]:
    """The settings of a long job (``pipeline``, ``study``): a preset, the config file's keys, then ``--set`` on top.

    The preset is ``get_preset(name)`` of ``preset`` (``--preset``), else of the file's ``preset:`` key; each
    layer is applied with :func:`apply_overrides`.

    Args:
        presets: the preset names, for the message when neither names one.
        aside: top-level keys that are not fields of the config and that the caller applies itself (the
            pipeline's ``condition`` and ``task_kwargs``): taken out of every layer and returned, a later
            layer's value winning and a mapping (or dotted keys under the key, ``task_kwargs.clearance``)
            merged into the earlier layers'.

    Returns:
        ``(config, {key: value})`` with the ``aside`` keys that some layer set.
    """
    name = preset
    layers = []
    if config_file is not None:
        data = load_config_file(config_file)
        special = {k: data.pop(k) for k in SPECIAL_KEYS if k in data}
        if name is None:
            name = special.get("preset")
        layers.append((f"--config {config_file}", flatten(data)))
    layers.append(("--set", parse_set(sets)))
    if name is None:
        names = f" ({', '.join(sorted(presets))})" if presets else ""
        raise ValueError(f"give --preset{names}, or a --config file that names one (preset: quick)")
    config = get_preset(name)
    taken: dict[str, Any] = {}
    for where, keys in layers:
        for key in aside:
            _take(keys, key, taken)
        config = apply_overrides(config, keys, where=where)
    return config, taken


def _take(keys: dict[str, Any], key: str, taken: dict[str, Any]) -> None:
    """Move ``key`` (and the dotted keys under it) from one layer's ``keys`` into ``taken`` (see :func:`resolve`)."""
    dotted = [k for k in keys if k.startswith(key + ".")]
    if key not in keys and not dotted:
        return
    value = keys.pop(key, None)
    if dotted or isinstance(value, dict):
        value = dict(value or {})
        for k in dotted:
            value = set_path(value, k.partition(".")[2], keys.pop(k))
        earlier = taken.get(key)
        value = {**earlier, **value} if isinstance(earlier, dict) else value
    taken[key] = value
