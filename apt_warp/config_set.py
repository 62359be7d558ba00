"""``--set section.field=value``: one generic way to change any field of a stage's dataclass configs.

A path is dotted from the section down (``env.rewards.weights.lin_vel_tracking=2.0``,
``env.terminations.max_roll_rad=0.9``, ``teacher.learning_rate=1e-4``): each part names a field of a
dataclass, or a key of a dict field (the S3 weights). The value text is read against the field's type
(bool, int, float, str, ``None`` for optional fields, tuples, ``Literal``, ``Enum``); a path or value
that does not fit is a :class:`SetError` naming the valid fields (and the closest one) or the expected
type. A nested config that is ``None`` where ``None`` means its defaults (a dataclass's
``NONE_MEANS_DEFAULTS``, field -> factory) is set on those defaults. The changed config is rebuilt with
:func:`dataclasses.replace`, so its own checks (``__post_init__``) run on the result.

Values that are not text (the typed value of an argparse flag that aliases a field) are checked
against the same types, so a flag and ``--set`` take one path into a config.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import enum
import json
import types
import typing
from pathlib import Path

_TRUE, _FALSE, _NONE = ("true", "yes", "on", "1"), ("false", "no", "off", "0"), ("none", "null")


class SetError(ValueError):
    """A ``--set`` path or value that does not fit the config."""


def parse_assignment(text: str) -> tuple[str, str, str]:
    """``"env.rewards.composition=sum"`` -> ``("env", "rewards.composition", "sum")``."""
    path, eq, value = text.partition("=")
    section, dot, rest = path.strip().partition(".")
    if not eq or not dot or not section or not rest:
        raise SetError(f"--set {text!r}: expected SECTION.FIELD=VALUE, e.g. env.rewards.weights.lin_vel_tracking=2.0")
    return section, rest, value.strip()


def close_match(name: str, valid) -> str:
    """' (did you mean X?)' for the valid name closest to ``name``, or ''."""
    found = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.6)
    return f" (did you mean {found[0]!r}?)" if found else ""


def set_fields(cfg, changes: dict[str, object], where: str = ""):
    """``cfg`` (a dataclass) with each dotted field of ``changes`` set to its value (text is parsed,
    other values checked); ``where`` prefixes the paths in error messages (e.g. ``"env."``)."""
    for path, value in changes.items():
        cfg = set_field(cfg, path, value, where)
    return cfg


def set_field(cfg, path: str, value, where: str = ""):
    """``cfg`` with the dotted field ``path`` set to ``value``; see :func:`set_fields`."""
    head, _, rest = path.partition(".")
    names = [f.name for f in dataclasses.fields(cfg)]
    if head not in names:
        raise SetError(f"{where}{head}: not a field of {type(cfg).__name__}{close_match(head, names)}; "
                       f"valid: {', '.join(names)}")
    here, current = f"{where}{head}", getattr(cfg, head)
    if rest:
        if dataclasses.is_dataclass(current):
            new = set_field(current, rest, value, here + ".")
        elif isinstance(current, dict):
            new = _set_key(current, rest, value, here)
        elif current is None and head in getattr(type(cfg), "NONE_MEANS_DEFAULTS", {}):
            # None stands for the nested config's defaults here: set the field on those
            new = set_field(type(cfg).NONE_MEANS_DEFAULTS[head](), rest, value, here + ".")
        elif current is None:
            raise SetError(f"{here} is None in this config (off, or not part of this preset), so it has no "
                           f"field {rest!r}")
        else:
            raise SetError(f"{here} is a {type(current).__name__}, not a config with fields ({here}.{rest})")
    else:
        if dataclasses.is_dataclass(current):
            sub = [f.name for f in dataclasses.fields(current)]
            raise SetError(f"{here} is a config, not a value: set one of its fields ({here}.FIELD; {', '.join(sub)})")
        new = convert(value, typing.get_type_hints(type(cfg))[head], here)
    try:
        return dataclasses.replace(cfg, **{head: new})
    except (TypeError, ValueError) as e:
        raise SetError(f"{here}={value!r}: {e}") from None


def _set_key(table: dict, path: str, value, where: str) -> dict:
    key, dot, rest = path.partition(".")
    if dot or key not in table:
        raise SetError(f"{where}.{path}: not a key of {where}{close_match(path, table)}; valid: {', '.join(table)}")
    old = table[key]
    tp = type(old) if not isinstance(old, (int, float)) or isinstance(old, bool) else float
    return {**table, key: convert(value, tp, f"{where}.{key}")}


def type_name(tp) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def convert(value, tp, where: str):
    """``value`` (text from the command line, or a typed value) as type ``tp``; :class:`SetError` if it
    does not fit."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is object or tp is typing.Any:
        return _literal(value) if isinstance(value, str) else value
    if origin in (typing.Union, types.UnionType):
        if _is_none(value) and type(None) in args:
            return None
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                return convert(value, option, where)
            except SetError:
                errors.append(type_name(option))
        raise SetError(f"{where}={value!r}: expected {' or '.join(errors + (['None'] if type(None) in args else []))}")
    if origin is typing.Literal:
        if value in args:
            return value
        raise SetError(f"{where}={value!r}: expected one of {', '.join(map(repr, args))}{close_match(str(value), map(str, args))}")
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        for member in tp:
            if value in (member, member.name, member.value, str(member.value)):
                return member
        raise SetError(f"{where}={value!r}: expected one of {', '.join(m.name for m in tp)}")
    if origin in (tuple, list):
        items = _sequence(value, where)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(items) != len(args):
                raise SetError(f"{where}={value!r}: expected {len(args)} values ({type_name(tp)}), got {len(items)}")
            return tuple(convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(items, args)))
        item_tp = args[0] if args else object
        return origin(convert(v, item_tp, f"{where}[{i}]") for i, v in enumerate(items))
    if origin is dict or tp is dict:
        parsed = json.loads(value) if isinstance(value, str) else value
        if not isinstance(parsed, dict):
            raise SetError(f"{where}={value!r}: expected a JSON object")
        return parsed
    if tp is bool:
        text = str(value).lower()
        if isinstance(value, bool) or text in _TRUE + _FALSE:
            return value if isinstance(value, bool) else text in _TRUE
        raise SetError(f"{where}={value!r}: expected a bool (true/false)")
    if tp in (int, float):
        if isinstance(value, bool) or (tp is int and isinstance(value, float)):
            raise SetError(f"{where}={value!r}: expected {tp.__name__}")
        try:
            return tp(value)
        except (TypeError, ValueError):
            raise SetError(f"{where}={value!r}: expected {tp.__name__}") from None
    if tp is str:
        if not isinstance(value, str):
            raise SetError(f"{where}={value!r}: expected str")
        return value
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise SetError(f"{where}: fields of type {type_name(tp)} cannot be set from the command line")


def _is_none(value) -> bool:
    return value is None or (isinstance(value, str) and value.lower() in _NONE)


def _literal(text: str):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _sequence(value, where: str) -> list:
    """Items of a tuple value: a Python/JSON literal ``(0.5, 1.0)`` / ``[a, b]``, or ``a,b`` text."""
    if isinstance(value, (tuple, list)):
        return list(value)
    if not isinstance(value, str):
        raise SetError(f"{where}={value!r}: expected a sequence")
    text = value.strip()
    if text and text[0] in "([":
        try:
            parsed = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            raise SetError(f"{where}={value!r}: not a readable tuple, e.g. (0.5, 1.25) or 0.5,1.25") from None
        return list(parsed) if isinstance(parsed, (tuple, list)) else [parsed]
    return [] if not text else [t.strip() for t in text.split(",")]


# ---------------------------------------------------------------------- the resolved config of a run
def plain(cfg):
    """Plain data (dicts, lists, numbers, strings, None) of a dataclass config, for JSON."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: plain(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (list, tuple)):
        return [plain(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: plain(v) for k, v in cfg.items()}
    if isinstance(cfg, enum.Enum):
        return cfg.name
    return cfg


def differences(a: dict, b: dict, prefix: str = "") -> list[tuple[str, object]]:
    """(dotted name, value in ``a``) of every leaf where the plain configs ``a`` and ``b`` differ."""
    out = []
    for k, va in a.items():
        vb = b.get(k) if isinstance(b, dict) else None
        if isinstance(va, dict) and isinstance(vb, dict):
            out += differences(va, vb, f"{prefix}{k}.")
        elif isinstance(va, dict):  # a sub-config the defaults lack (a terrain): too long for one line
            out.append((f"{prefix}{k}", f"<{len(va)} fields>"))
        elif va != vb:
            out.append((f"{prefix}{k}", va))
    return out


def write_resolved_config(out: str | Path, sections: dict[str, object], sets: list[str], tag: str) -> Path:
    """Write ``out/resolved_config.json`` (every field of each section's config, and the ``--set``
    assignments given) and print the fields that differ from each config class's defaults."""
    path = Path(out) / "resolved_config.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"set": list(sets), **{name: plain(cfg) for name, cfg in sections.items() if cfg is not None}}
    path.write_text(json.dumps(data, indent=2))
    print(f"[{tag}] resolved config -> {path}" + (f" (--set {' '.join(sets)})" if sets else ""))
    for name, cfg in sections.items():
        if cfg is None:
            continue
        try:
            rows = differences(data[name], plain(type(cfg)()))
        except TypeError:  # a config class without defaults for every field
            rows = []
        shown = ", ".join(f"{k}={v!r}" for k, v in rows) or "the defaults"
        print(f"[{tag}]   {name} ({type(cfg).__name__}): {shown}")
    return path
