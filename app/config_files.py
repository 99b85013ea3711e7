"""Reading, overriding, checking and writing config trees (a run's and other commands' roots).

The root of a run is :class:`~app.config.RunConfig`; commands with another job (the data
generator, the trainer) load their own root dataclass the same way. A run's config is the
packaged ``app/configs/default.yaml`` (or the file ``--config`` names), then the command's
shortcut flags (``--seed``, ``--estimator``, ...), then ``--set key=value``
overrides with dotted keys (``--set tree.thresholds.flatness.enter=0.96``; the value is read as
YAML, so ``[1, 2]``, ``null`` and ``true`` work). Setting a choice's ``type`` to another kind
(``--set estimator.type=oracle``) starts that section afresh from the new kind's defaults.

Errors are one line (:class:`ConfigError`) naming the key, the value and what is allowed.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import io
import typing
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import draccus
import numpy as np
import yaml

from app.config import RunConfig
from app.plugins import load_plugins

CONFIGS = "configs"
DEFAULT_CONFIG = "default.yaml"

Override = tuple[str, Any]
"""A dotted key and its value."""


class ConfigError(ValueError):
    """A config that cannot be read or built; the message is one line naming the key."""


def packaged_config(name: str = DEFAULT_CONFIG) -> Path:
    """The path of a config file shipped in the package (``app/configs/<name>``)."""
    return Path(str(resources.files("app").joinpath(CONFIGS, name)))


def parse_override(text: str) -> Override:
    """``key=value`` as ``(key, value)``, the value read as YAML.

    Raises:
        ConfigError: no ``=``, an empty key, or a value that is not valid YAML.
    """
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE with a dotted key")
    try:
        return key, yaml.safe_load(value) if value.strip() else ""
    except yaml.YAMLError as error:
        raise ConfigError(f"--set {key}: {value!r} is not a valid YAML value ({error})") from None


def read_yaml(path: Path) -> dict[str, Any]:
    """The mapping in a YAML config file.

    Raises:
        ConfigError: a missing or unreadable file, or one that does not hold a mapping.
    """
    try:
        data = yaml.safe_load(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except (OSError, yaml.YAMLError) as error:
        raise ConfigError(f"config file {path} cannot be read: {_one_line(error)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"config file {path} must hold a mapping of keys, got {type(data).__name__}"
        )
    return data


def load_config(
    path: Path | None = None,
    overrides: Iterable[Override] = (),
    base: Any = None,
    root: type = RunConfig,
    packaged: str | None = DEFAULT_CONFIG,
) -> Any:
    """The resolved config of a file and its overrides.

    Args:
        path: a YAML config file; None reads the packaged file ``packaged``.
        overrides: ``(dotted key, value)`` pairs applied in order after the file.
        base: the config whose values the file's keys change (default: ``root()``).
        root: the config tree's root dataclass.
        packaged: the packaged config file read when ``path`` is None (None: none, only
            ``base``).

    Raises:
        ConfigError: an unknown key, a wrong type, an invalid value, an unknown ``type`` of a
            plug-in point, or a derived value set to something else than what it follows from.
    """
    load_plugins()
    defaults = encode(base) if base is not None else _defaults(root)
    if path is not None:
        given = read_yaml(path)
    else:
        given = {} if packaged is None else read_yaml(packaged_config(packaged))
    for key, value in overrides:
        _set(given, key.split("."), value)
    return _resolve(defaults, given, root)


def _defaults(root: type) -> dict[str, Any]:
    """The encoded default of ``root``; empty when it has required fields (the input names them)."""
    try:
        return encode(root())
    except TypeError:
        return {}


def encode(config: Any) -> dict[str, Any]:
    """The config as plain YAML/JSON values (paths as strings), choices with their ``type``."""
    return _plain(draccus.encode(config))


def dump(config: Any) -> str:
    """The config as YAML text, as ``rtff config show`` prints it."""
    stream = io.StringIO()
    yaml.safe_dump(encode(config), stream, sort_keys=False, allow_unicode=True)
    return stream.getvalue()


def with_overrides(config: Any, overrides: Iterable[Override]) -> Any:
    """``config`` with dotted overrides applied (as :func:`load_config` applies them)."""
    return load_config(overrides=overrides, base=config, root=type(config), packaged=None)


def _resolve(defaults: dict[str, Any], given: dict[str, Any], root: type) -> Any:
    """``given`` over ``defaults``; derived keys are set aside and must equal what is derived."""
    derived: list[tuple[str, Any]] = []
    config = _decode(root, _merge(defaults, given, root, "", derived))
    for path, value in derived:
        resolved = config
        for part in path.split("."):
            resolved = getattr(resolved, part)
        resolved = _plain(draccus.encode(resolved))
        if resolved != _plain(value):
            source = _field_of(config, path).metadata["derived_from"]
            raise ConfigError(
                f"{path} follows from {source} (here {resolved}); set that instead of {value!r}"
            )
    return config


def _field_of(config: Any, path: str) -> dataclasses.Field:
    *parents, name = path.split(".")
    for part in parents:
        config = getattr(config, part)
    return next(f for f in dataclasses.fields(config) if f.name == name)


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, enum.Enum):
        return value.value
    return value


def _set(tree: dict[str, Any], parts: list[str], value: Any) -> None:
    if any(not part for part in parts):
        raise ConfigError(f"--set {'.'.join(parts)}: empty part in the dotted key")
    node = tree
    for k, part in enumerate(parts[:-1]):
        child = node.get(part)
        if not isinstance(child, dict):
            if child is not None:
                raise ConfigError(f"{'.'.join(parts[: k + 1])} is a value, not a section")
            child = node[part] = {}
        node = child
    last = parts[-1]
    if last == draccus.CHOICE_TYPE_KEY and node.get(last) not in (None, value):
        node.clear()  # another kind: the section starts from that kind's defaults
    node[last] = value


def _choice_class(base: type, name: Any, path: str) -> type:
    known = base.get_known_choices()
    if name not in known:
        raise ConfigError(
            f"{path}.type: unknown kind {name!r}; known: {', '.join(sorted(known)) or 'none'}"
        )
    return known[name]


def _merge(defaults: Any, given: Any, cls: Any, path: str, derived: list) -> Any:
    """``given`` laid over ``defaults`` (both plain), checking the keys against ``cls``.

    Keys of derived fields are not laid over; they are appended to ``derived`` with their path.
    """
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)) or not isinstance(given, dict):
        return given
    if issubclass(cls, draccus.ChoiceRegistry):
        kind = given.get("type", (defaults or {}).get("type"))
        choice = _choice_class(cls, kind, path or "config")
        if not isinstance(defaults, dict) or defaults.get("type") != kind:
            defaults = {"type": kind, **encode(choice())}
        cls = choice
    if not isinstance(defaults, dict):
        defaults = {}
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    merged = dict(defaults)
    for key, value in given.items():
        where = f"{path}.{key}" if path else key
        if key == "type" and issubclass(cls, draccus.ChoiceRegistry):
            merged[key] = value
            continue
        if key not in fields:
            raise ConfigError(
                f"{where}: unknown key; {path or 'the config'} has {', '.join(sorted(fields))}"
            )
        if "derived_from" in fields[key].metadata:
            derived.append((where, value))
            continue
        merged[key] = _merge(defaults.get(key), value, _dataclass_of(hints[key]), where, derived)
    return merged


def _dataclass_of(hint: Any) -> Any:
    """The dataclass a field's type names (through ``X | None``), else the hint itself."""
    if dataclasses.is_dataclass(hint):
        return hint
    for arg in typing.get_args(hint):
        if isinstance(arg, type) and dataclasses.is_dataclass(arg):
            return arg
    return hint


def _list_of_dataclasses(hint: Any) -> bool:
    """Whether a field's type is ``list[X]`` of a dataclass ``X``."""
    args = typing.get_args(hint)
    return typing.get_origin(hint) is list and len(args) == 1 and dataclasses.is_dataclass(args[0])


def _decode(root: type, data: dict[str, Any]) -> Any:
    try:
        return draccus.decode(root, data)
    except Exception:  # draccus raises whatever the decoders raise; _locate names the key
        raise ConfigError(_locate(root, data, "")) from None


def _locate(cls: Any, data: Any, path: str) -> str:
    """One line naming the innermost section of ``data`` that does not decode, and why."""
    if isinstance(cls, type) and issubclass(cls, draccus.ChoiceRegistry) and isinstance(data, dict):
        try:
            cls = _choice_class(cls, data.get("type"), path)
        except ConfigError as error:
            return str(error)
        data = {k: v for k, v in data.items() if k != "type"}
    if isinstance(cls, type) and dataclasses.is_dataclass(cls) and isinstance(data, dict):
        hints = typing.get_type_hints(cls)
        names = sorted(f.name for f in dataclasses.fields(cls))
        for key, value in data.items():
            where = f"{path}.{key}" if path else key
            if key not in names:
                return f"{where}: unknown key; {path or 'the config'} has {', '.join(names)}"
            inner = _dataclass_of(hints[key])
            try:
                draccus.decode(hints[key], value)
            except Exception:
                if isinstance(value, dict) and dataclasses.is_dataclass(inner):
                    return _locate(inner, value, where)
                if isinstance(value, list) and _list_of_dataclasses(hints[key]):
                    (item,) = typing.get_args(hints[key])
                    for index, element in enumerate(value):
                        try:
                            draccus.decode(item, element)
                        except Exception:
                            return _locate(item, element, f"{where}[{index}]")
                return f"{where}: {value!r} is not a valid {_type_name(hints[key])}"
        try:
            draccus.decode(cls, data)
        except Exception as error:
            return f"{path or 'config'}: {_cause(error)}"
    return f"{path or 'config'}: {data!r} is not valid"


def _cause(error: BaseException) -> str:
    """The first error in the chain that is not draccus's wrapper around it."""
    while isinstance(error, draccus.utils.ParsingError | draccus.utils.DecodingError):
        inner = error.__cause__ or error.__context__
        if inner is None:
            break
        error = inner
    return _one_line(error)


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())


def _type_name(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def add_config_arguments(
    parser: argparse.ArgumentParser,
    config_help: str = "YAML config file (default: the packaged app/configs/default.yaml)",
    set_help: str = "override one key of the config, e.g. --set "
    "tree.thresholds.flatness.enter=0.96 (repeatable; applied after the shortcut flags)",
) -> None:
    """The ``--config`` and ``--set`` flags every command that builds a config takes."""
    parser.add_argument("--config", type=Path, metavar="PATH", help=config_help)
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=set_help,
    )


def config_from_arguments(
    args: argparse.Namespace,
    shortcuts: Iterable[Override],
    root: type = RunConfig,
    packaged: str | None = DEFAULT_CONFIG,
    base: Any = None,
    flags: Mapping[str, str] | None = None,
) -> Any:
    """The config of ``--config``, then the command's shortcut overrides, then ``--set``.

    Args:
        args: parsed flags with ``config`` and ``overrides`` (see :func:`add_config_arguments`).
        shortcuts: the overrides the command's own flags stand for.
        root: the config tree's root dataclass.
        packaged: the packaged config file read without ``--config``.
        base: the config the file's keys change (default: ``root()``).
        flags: dotted key -> the flag that sets it; an error about a key that a given flag set
            (and no ``--set`` changed after it) names the flag.

    Raises:
        ConfigError: as :func:`load_config`, naming the flag where one set the key.
    """
    shortcuts = list(shortcuts)
    explicit = [parse_override(text) for text in args.overrides]
    set_by_flag = {key for key, _ in shortcuts} - {key for key, _ in explicit}
    named = {key: flag for key, flag in (flags or {}).items() if key in set_by_flag}
    try:
        return load_config(
            args.config, [*shortcuts, *explicit], base=base, root=root, packaged=packaged
        )
    except ConfigError as error:
        raise ConfigError(name_flag(str(error), named)) from None


def name_flag(message: str, flags: Mapping[str, str]) -> str:
    """``message`` with its leading key named by the flag that set it; unchanged otherwise.

    The key is the message's leading path (``coarse.type: …``) or that path and the field its
    text starts with (``task: timeout_s must …``), e.g. ``--timeout (task.timeout_s): must …``.
    """
    path, sep, rest = message.partition(": ")
    if not sep:
        return message
    field, _, tail = rest.partition(" ")
    field = field.rstrip(":")
    nested = field if path == "config" else f"{path}.{field}"
    for key, text in ((path, rest), (nested, tail)):
        if key in flags:
            return f"{flags[key]} ({key}): {text}"
    return message


def flag_names(keys: Mapping[str, str]) -> dict[str, str]:
    """``{dotted key: "--flag-name"}`` of a ``{flag attribute: dotted key}`` table."""
    return {key: "--" + flag.replace("_", "-") for flag, key in keys.items()}


def given_flags(args: argparse.Namespace, keys: Mapping[str, str]) -> list[Override]:
    """``(config key, value)`` of each flag in ``keys`` (flag name -> dotted key) that was given.

    A flag counts as given when its value is not None (paths become strings), so such flags
    default to None and the config's own value stands otherwise.
    """
    pairs = []
    for flag, key in keys.items():
        value = getattr(args, flag)
        if value is not None:
            pairs.append((key, str(value) if isinstance(value, Path) else value))
    return pairs
