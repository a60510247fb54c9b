"""Loading scenario files: safe YAML -> ``--set`` overrides -> validated, frozen ``Scenario``.

Every problem becomes one line ``FILE: key.path: found X; expected Y`` inside a single
``ConfigError`` (first five problems, then ``... and N more problems``). Nothing raw escapes:
no yaml, pydantic, Unicode or Recursion exception, and a hostile file cannot run code, exhaust
memory or write anything (SAFETY.md rule 7, figure 10).

The YAML dialect is PyYAML's safe YAML 1.1 with four changes: duplicate keys are an error; explicit
tags are limited to the plain ones (``!!str !!int !!float !!bool !!null !!seq !!map``); dates stay
strings; and ``1e-3`` (no dot, as in YAML 1.2 and JSON) is a float, not a string.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import stat
import sys
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, Sequence, Union

import yaml
from pydantic import BaseModel, ValidationError
from yaml.events import AliasEvent, ScalarEvent
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from jppd_core.config import Scenario
from jppd_core.errors import ConfigError

__all__ = [
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "MAX_NODES",
    "MAX_PROBLEMS_SHOWN",
    "ScenarioLoader",
    "load_scenario",
    "load_yaml_file",
    "main_validate",
    "validate_file",
]

MAX_FILE_BYTES = 1 << 20  # refuse larger files before reading them
MAX_NODES = 50_000  # YAML values, also after expanding aliases (a billion-laughs file has 1e9)
MAX_DEPTH = 64  # nested lists / mappings, after expanding aliases
MAX_INT_CHARS = 64  # longer integer literals are refused before int() sees them
MAX_PROBLEMS_SHOWN = 5
FOUND_WIDTH = 40  # the `found` part of a line is shortened to about this many characters

_TAG = "tag:yaml.org,2002:"
_SCALAR_TAGS = {_TAG + t for t in ("str", "int", "float", "bool", "null")}
_ALLOWED_TAGS = _SCALAR_TAGS | {_TAG + "seq", _TAG + "map"}
_KIND_TAG = {SequenceNode: _TAG + "seq", MappingNode: _TAG + "map"}
_PLAIN_KEY = re.compile(r"[A-Za-z0-9_\-]+")
_Lines = dict[tuple[Any, ...], int]  # key path -> 1-based line of its value in the file
_Origins = dict[tuple[Any, ...], str]  # key path -> the --set item that put the value there


class _Problem(Exception):
    """One problem found while loading; becomes one line once the file name is known."""

    def __init__(self, where: str, found: str, expected: str):
        super().__init__(f"{where}: found {found}; expected {expected}")
        self.where, self.found, self.expected = where, found, expected

    def line(self, file: str) -> str:
        where = f"{self.where}: " if self.where else ""
        return f"{file}: {where}found {self.found}; expected {self.expected}"


# ------------------------------------------------------------------------------------- display
def _brief(value: Any, level: int = 0) -> str:
    # Like reprlib, but keeps mapping order and never walks more than a few items of anything.
    if isinstance(value, dict):
        if level >= 2:
            return "{...}" if value else "{}"
        items = [f"{_brief(k, level + 1)}: {_brief(v, level + 1)}" for k, v in list(value.items())[:4]]
        return "{" + ", ".join(items) + (", ..." if len(value) > 4 else "") + "}"
    if isinstance(value, (list, tuple)):
        if level >= 2:
            return "[...]" if value else "[]"
        items = [_brief(v, level + 1) for v in value[:6]]
        return "[" + ", ".join(items) + (", ..." if len(value) > 6 else "") + "]"
    if isinstance(value, str) and len(value) > 2 * FOUND_WIDTH:
        value = value[: 2 * FOUND_WIDTH]
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    return repr(value)


def _short(value: Any) -> str:
    """``repr`` of ``value``, cut to about ``FOUND_WIDTH`` characters, on one line."""
    try:
        text = _brief(value)
    except Exception:  # a hostile __repr__ cannot come out of safe YAML; keep the line anyway
        text = f"<{type(value).__name__}>"
    return _clip(text)


def _clip(text: str, width: int = FOUND_WIDTH) -> str:
    """``text`` without quotes, control characters escaped, cut to about ``width`` characters."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return text if len(text) <= width else text[: width - 3] + "..."


def _key_text(seg: Any) -> str:
    if isinstance(seg, int) and not isinstance(seg, bool):
        return str(seg)
    if isinstance(seg, str) and _PLAIN_KEY.fullmatch(seg) and len(seg) <= FOUND_WIDTH:
        return seg
    return _short(seg)


def _path_text(path: Sequence[Any]) -> str:
    if not path:
        return "(top level)"
    keys = [_key_text(s) for s in path]
    return ".".join(keys if len(keys) <= 12 else [*keys[:6], "...", *keys[-4:]])


def _mark_text(mark: Any) -> str:
    return f"line {mark.line + 1}:{mark.column + 1}" if mark is not None else "line ?"


def _tag_text(tag: str) -> str:
    return "!!" + tag[len(_TAG):] if tag.startswith(_TAG) else tag


def _count(n: int, what: str) -> str:
    return f"{n} {what}" if n == 1 else f"{n} {what}s"


# ---------------------------------------------------------------------------------------- YAML
_FLOAT_12 = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")


class ScenarioLoader(yaml.SafeLoader):
    """PyYAML's pure-Python ``SafeLoader`` hardened for scenario files.

    Refuses, with the key path and line: duplicate keys, non-scalar keys, explicit tags other
    than the plain ones, scalars that do not match their explicit tag, integer literals longer
    than ``MAX_INT_CHARS``, nesting deeper than ``MAX_DEPTH``, and documents that expand to more
    than ``MAX_NODES`` nodes (alias bombs) or refer to themselves. Every check runs on the node
    graph before any Python object is built, and composing stops at ``MAX_NODES``, so time and
    memory stay bounded (about 1 s and 30 MB at worst) whatever the file holds.

    Args:
        text: the YAML text.
    Raises:
        _Problem: from ``compose_node`` and ``get_single_node``; ``yaml.YAMLError`` for syntax.
    """

    def __init__(self, text: str):
        super().__init__(text)
        self._path: list[Any] = []  # key path of the node being composed
        self._depth = 0
        self._nodes = 0  # nodes composed so far (aliases not counted; _check_expansion counts them)
        self._seen: dict[int, dict[tuple[str, str], Any]] = {}  # id(mapping) -> key -> mark
        self.lines: _Lines = {}  # key path -> 1-based line of its value

    def _refuse(self, found: str, mark: Any, expected: str, path: Sequence[Any] | None = None) -> _Problem:
        where = _path_text(self._path if path is None else path)
        return _Problem(where, f"{found} ({_mark_text(mark)})", expected)

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        is_key = isinstance(parent, MappingNode) and index is None
        seg: Any = None
        if isinstance(parent, SequenceNode):
            seg = index
        elif isinstance(parent, MappingNode) and index is not None:
            seg = index.value if isinstance(index, ScalarNode) else "?"
        pushed = seg is not None
        if pushed:
            self._path.append(seg)
        self._depth += 1
        try:
            event = self.peek_event()
            mark = event.start_mark
            if self._depth > MAX_DEPTH:
                raise self._refuse(f"nesting deeper than {MAX_DEPTH} levels", mark,
                                   f"at most {MAX_DEPTH} levels of nested lists and mappings")
            if not isinstance(event, AliasEvent):
                self._nodes += 1
                if self._nodes > MAX_NODES:
                    raise self._refuse(f"more than {MAX_NODES:,} values", mark,
                                       f"at most {MAX_NODES:,} values in a scenario file", path=())
            if is_key and not isinstance(event, (ScalarEvent, AliasEvent)):
                raise self._refuse("a list or mapping used as a key", mark, "a plain key such as 'name:'")
            tag = getattr(event, "tag", None)
            if tag not in (None, "!") and tag not in _ALLOWED_TAGS:
                raise self._refuse(f"tag '{_clip(_tag_text(tag), 80)}'", mark,
                                   "a plain YAML value without tags (allowed: !!str, !!int, !!float, "
                                   "!!bool, !!null, !!seq, !!map)")
            node = super().compose_node(parent, index)
            if isinstance(event, AliasEvent):
                if is_key and not isinstance(node, ScalarNode):
                    raise self._refuse("an alias to a list or mapping used as a key", mark, "a plain key")
            else:
                self._check_node(node, tag not in (None, "!"), is_key)
            if is_key:
                self._check_duplicate(parent, node, mark)  # type: ignore[arg-type]
            elif pushed:
                self.lines.setdefault(tuple(self._path), mark.line + 1)
            return node
        finally:
            self._depth -= 1
            if pushed:
                self._path.pop()

    def _check_node(self, node: Node, explicit: bool, is_key: bool) -> None:
        mark = node.start_mark
        if not isinstance(node, ScalarNode):
            if node.tag != _KIND_TAG[type(node)]:
                kind = "list" if isinstance(node, SequenceNode) else "mapping"
                raise self._refuse(f"tag {_tag_text(node.tag)} on a {kind}", mark,
                                   "!!seq on lists and !!map on mappings, or no tag")
            return
        if node.tag == _TAG + "merge":
            if not is_key:
                raise self._refuse("'<<' as a value", mark,
                                   "'<<' only as a merge key ('<<: *defaults'), or quoted")
            return
        if node.tag not in _SCALAR_TAGS:
            raise self._refuse(f"tag {_tag_text(node.tag)} on a plain value", mark,
                               "a tag for plain values (!!str, !!int, !!float, !!bool, !!null)")
        if explicit and node.tag != _TAG + "str":
            implied = self.resolve(ScalarNode, node.value, (True, False))
            if implied != node.tag and not (node.tag == _TAG + "float" and implied == _TAG + "int"):
                raise self._refuse(f"{_tag_text(node.tag)} {_short(node.value)}", mark,
                                   f"a value that is a valid {_tag_text(node.tag)[2:]}")
        if node.tag == _TAG + "int" and len(node.value) > MAX_INT_CHARS:
            raise self._refuse(f"an integer of {len(node.value):,} characters", mark,
                               f"an integer of at most {MAX_INT_CHARS} characters")

    def _check_duplicate(self, mapping: MappingNode, key: Node, mark: Any) -> None:
        seen = self._seen.setdefault(id(mapping), {})
        ident = (key.tag, key.value)
        if ident in seen:
            raise _Problem(_path_text([*self._path, key.value]),
                           f"a second {_short(key.value)} key ({_mark_text(mark)}, the first is on line "
                           f"{seen[ident].line + 1})", "each key at most once in a mapping")
        seen[ident] = mark

    def get_single_node(self) -> Node | None:
        node = super().get_single_node()
        if node is not None:
            _check_expansion(node)
        return node


# YAML 1.1 resolvers minus timestamps (dates stay strings) and `=` (SafeLoader has no constructor
# for it), plus the YAML 1.2 / JSON float spelling without a dot (`1e-3`).
ScenarioLoader.yaml_implicit_resolvers = {
    ch: kept
    for ch, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    if (kept := [(tag, rx) for tag, rx in resolvers if tag not in (_TAG + "timestamp", _TAG + "value")])
}
ScenarioLoader.add_implicit_resolver(_TAG + "float", _FLOAT_12, list("-+0123456789."))


def _children(node: Node) -> list[Node]:
    if isinstance(node, SequenceNode):
        return node.value
    if isinstance(node, MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _check_expansion(root: Node) -> None:
    """Refuse node graphs that expand past ``MAX_NODES`` nodes or ``MAX_DEPTH`` levels, or loop.

    Iterative and memoised by node identity, so it costs one visit per distinct node however
    often aliases repeat it.
    """
    done: dict[int, tuple[int, int]] = {}  # id(node) -> (expanded nodes, expanded depth)
    active: set[int] = set()
    stack: list[tuple[Node, Any]] = [(root, iter(_children(root)))]
    active.add(id(root))
    while stack:
        node, todo = stack[-1]
        child = next(todo, None)
        if child is not None:
            cid = id(child)
            if cid in done:
                continue
            if cid in active:
                raise _Problem("", f"an alias that refers to itself ({_mark_text(child.start_mark)})",
                               "a document without recursive aliases")
            active.add(cid)
            stack.append((child, iter(_children(child))))
            continue
        stack.pop()
        active.discard(id(node))
        kids = [done[id(c)] for c in _children(node)]
        size = 1 + sum(k[0] for k in kids)
        depth = 1 + max((k[1] for k in kids), default=0)
        if size > MAX_NODES:
            raise _Problem("", f"aliases expanding to more than {MAX_NODES:,} values "
                               f"({_mark_text(node.start_mark)})",
                           f"at most {MAX_NODES:,} values after expanding aliases (no alias bombs)")
        if depth > MAX_DEPTH:
            raise _Problem("", f"aliases nesting deeper than {MAX_DEPTH} levels "
                               f"({_mark_text(node.start_mark)})",
                           f"at most {MAX_DEPTH} levels of nested lists and mappings")
        done[id(node)] = (size, depth)


def _yaml_error(err: yaml.YAMLError, text: str) -> _Problem:
    if isinstance(err, yaml.reader.ReaderError):
        line = text.count("\n", 0, err.position) + 1
        col = err.position - (text.rfind("\n", 0, err.position) + 1) + 1
        char = f"U+{err.character:04X}" if isinstance(err.character, int) else _short(err.character)
        return _Problem(f"line {line}:{col}", f"the control character {char}",
                        "printable text (no control characters except tab and newline)")
    if isinstance(err, yaml.MarkedYAMLError):
        mark = err.problem_mark or err.context_mark
        if "single document" in str(err.context):
            return _Problem(_mark_text(mark), "a second YAML document ('---')", "a single document per file")
        if "duplicate anchor" in str(err.context):
            name = re.search(r"anchor '([^']*)'", str(err.context))
            first = f", the first at {_mark_text(err.context_mark)}" if err.context_mark else ""
            anchor = _clip(name.group(1) if name else "?")
            return _Problem(_mark_text(mark), f"a second anchor &{anchor}{first}",
                            "each anchor name (&name) once per file")
        what = err.problem or err.context or "a syntax error"
        if err.context and err.problem and err.context_mark is not None:
            what = f"{what} ({err.context} at {_mark_text(err.context_mark)})"
        return _Problem(_mark_text(mark), f"invalid YAML: {_clip(what, 160)}",
                        "valid YAML (check indentation, colons, quotes and brackets)")
    return _Problem("", f"invalid YAML ({_clip(str(err), 160)})", "valid YAML")


def _parse_yaml(text: str) -> tuple[Any, _Lines, bool]:
    """Parse one YAML document from ``text``.

    Returns:
        (data, lines, empty): the plain Python value; key path -> 1-based line; whether the
        stream held no document at all.
    Raises:
        _Problem: for every refused input.
    """
    loader = None
    try:
        loader = ScenarioLoader(text)
        node = loader.get_single_node()
        if node is None:
            return None, {}, True
        return loader.construct_document(node), loader.lines, False
    except _Problem:
        raise
    except yaml.YAMLError as err:
        raise _yaml_error(err, text) from None
    except RecursionError:
        raise _Problem("", "nesting too deep to parse", f"at most {MAX_DEPTH} levels") from None
    except (ValueError, TypeError, OverflowError, KeyError, MemoryError) as err:
        raise _Problem("", f"a value YAML could not convert ({type(err).__name__}: {_short(str(err))})",
                       "plain numbers, strings, lists and mappings") from None
    finally:
        if loader is not None:
            loader.dispose()


def _read_text(name: str) -> str:
    """Read a scenario file as text, refusing non-files, big files and non-UTF-8 bytes."""
    try:
        st = os.stat(name)
    except FileNotFoundError:
        raise _Problem("", "no such file", "the path of an existing scenario file") from None
    except (OSError, ValueError) as err:
        raise _Problem("", f"a path that cannot be read ({getattr(err, 'strerror', None) or err})",
                       "a readable scenario file") from None
    if stat.S_ISDIR(st.st_mode):
        raise _Problem("", "a directory", "a scenario file")
    if not stat.S_ISREG(st.st_mode):
        raise _Problem("", "a special file (device, pipe or socket)", "a regular scenario file")
    too_big = _Problem("", f"a file of {st.st_size:,} bytes",
                       f"a file of at most {MAX_FILE_BYTES:,} bytes (1 MiB)")
    if st.st_size > MAX_FILE_BYTES:
        raise too_big
    try:
        with open(name, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)  # the file may grow after stat
    except OSError as err:
        raise _Problem("", f"a file that cannot be read ({err.strerror or err})",
                       "a readable scenario file") from None
    if len(raw) > MAX_FILE_BYTES:
        raise _Problem("", f"a file of more than {MAX_FILE_BYTES:,} bytes",
                       f"a file of at most {MAX_FILE_BYTES:,} bytes (1 MiB)")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = raw.count(b"\n", 0, err.start) + 1
        col = err.start - (raw.rfind(b"\n", 0, err.start) + 1) + 1
        raise _Problem(f"line {line}:{col}", f"the byte 0x{raw[err.start]:02x}, which is not UTF-8",
                       "a UTF-8 text file") from None


_TOP_KEYS = "name, family, world, robot, ..."


def _load_mapping(name: str) -> tuple[dict[str, Any], _Lines]:
    text = _read_text(name)
    data, lines, empty = _parse_yaml(text)
    if empty:
        raise _Problem("", "an empty file", f"a YAML mapping of scenario keys ({_TOP_KEYS})")
    if not isinstance(data, dict):
        raise _Problem("(top level)", f"{_short(data)} ({_kind(data)})",
                       f"a mapping of scenario keys ({_TOP_KEYS})")
    return data, lines


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    return {list: "a list", dict: "a mapping", str: "a string", bool: "a boolean", int: "an integer",
            float: "a number"}.get(type(value), type(value).__name__)


def load_yaml_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a scenario YAML file with the hardened safe loader.

    Args:
        path: the file; its name, as given, starts every problem line.
    Returns:
        The top-level mapping as plain Python data (dict, list, str, int, float, bool, None).
    Raises:
        ConfigError: one line ``FILE: where: found X; expected Y`` for: a missing, special or
            unreadable path; more than ``MAX_FILE_BYTES``; non-UTF-8 bytes or control characters;
            YAML syntax (with line:column); duplicate keys; explicit non-plain tags
            (``!!python/...``); alias bombs or recursive aliases; nesting past ``MAX_DEPTH``; an
            empty file; a top level that is not a mapping.
    """
    name = os.fspath(path)
    try:
        return _load_mapping(name)[0]
    except _Problem as p:
        raise ConfigError([p.line(name)]) from None


# ------------------------------------------------------------------------------ schema walking
@dataclass
class _Spot:
    """Where a key path lands in the schema: the bare type, its constraints, whether None is ok."""

    tp: Any
    meta: list[Any] = field(default_factory=list)
    optional: bool = False


_ANY = _Spot(Any)


def _spot(tp: Any, meta: Sequence[Any] = ()) -> _Spot:
    """Strip ``Annotated`` layers (collecting constraints) and ``| None`` from a type."""
    out = _Spot(tp, list(meta))
    while True:
        origin = typing.get_origin(out.tp)
        if origin is typing.Annotated:
            base, *extra = typing.get_args(out.tp)
            for m in extra:
                out.meta.extend(getattr(m, "metadata", None) or [m])
            out.tp = base
        elif origin in (Union, types.UnionType):
            every = typing.get_args(out.tp)
            args = [a for a in every if a is not type(None)]
            out.optional = out.optional or len(args) < len(every)
            if len(args) != 1:
                out.tp = Union[tuple(args)]
                return out
            out.tp = args[0]
        else:
            return out


def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _union_models(tp: Any) -> list[type[BaseModel]]:
    if typing.get_origin(tp) in (Union, types.UnionType):
        args = typing.get_args(tp)
        if args and all(_is_model(a) for a in args):
            return list(args)
    return []


def _tag_of(model: type[BaseModel]) -> str | None:
    f = model.model_fields.get("shape")
    if f is not None and typing.get_origin(f.annotation) is Literal:
        return typing.get_args(f.annotation)[0]
    return None


def _user_keys(model: type[BaseModel]) -> list[str]:
    return [f.alias or n for n, f in model.model_fields.items()]


def _model_field(model: type[BaseModel], key: Any) -> tuple[str, Any] | None:
    for n, f in model.model_fields.items():
        if key == (f.alias or n) or (key == n and model.model_config.get("populate_by_name")):
            return n, f
    return None


def _pick_member(members: list[type[BaseModel]], data: Any) -> type[BaseModel] | None:
    if isinstance(data, dict):
        for m in members:
            if data.get("shape") == _tag_of(m):
                return m
    return None


def _step(spot: _Spot, key: Any, data: Any = None) -> _Spot | None:
    """The schema one key (field name, alias or index) below ``spot``; None where there is none."""
    tp = spot.tp
    if tp is Any:
        return _ANY
    members = _union_models(tp)
    if members:
        chosen = _pick_member(members, data)
        for m in [chosen] if chosen else members:
            nxt = _step(_Spot(m), key, data)
            if nxt is not None:
                return nxt
        return None
    if _is_model(tp):
        hit = _model_field(tp, key)
        return _spot(hit[1].annotation, hit[1].metadata) if hit else None
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    is_index = isinstance(key, int) and not isinstance(key, bool)
    if origin is list and is_index:
        return _spot(args[0])
    if origin is tuple and is_index:
        if len(args) == 2 and args[1] is Ellipsis:
            return _spot(args[0])
        return _spot(args[key]) if 0 <= key < len(args) else None
    if origin is dict:
        return _spot(args[1])
    return None


def _walk(loc: Sequence[Any]) -> tuple[list[Any], _Spot | None, _Spot | None]:
    """Follow a pydantic error location through the schema.

    Returns:
        (path, parent, leaf): the location as the user's key path (union tags dropped), and the
        schema at its parent and at its end (None past what the schema knows).
    """
    spot: _Spot | None = _Spot(Scenario)
    parent: _Spot | None = None
    path: list[Any] = []
    for seg in loc:
        if spot is not None:
            members = _union_models(spot.tp)
            tagged = [m for m in members if _tag_of(m) == seg]
            if tagged:
                spot = _Spot(tagged[0])
                continue
        path.append(seg)
        parent = spot
        spot = _step(spot, seg) if spot is not None else None
    return path, parent, spot


# ---------------------------------------------------------------------------- expected, in words
def _num(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _bounds(meta: Sequence[Any]) -> str:
    lo = hi = ""
    for m in meta:
        if getattr(m, "ge", None) is not None:
            lo = f">= {_num(m.ge)}"
        if getattr(m, "gt", None) is not None:
            lo = f"> {_num(m.gt)}"
        if getattr(m, "le", None) is not None:
            hi = f"<= {_num(m.le)}"
        if getattr(m, "lt", None) is not None:
            hi = f"< {_num(m.lt)}"
    if lo.startswith(">=") and hi.startswith("<="):
        return f" from {lo[3:]} to {hi[3:]}"
    return "".join(f" {b}" for b in (lo, hi and (f"and {hi}" if lo else hi)) if b)


_PLURAL = {"a number": "numbers", "an integer": "integers", "a string": "strings", "a mapping": "mappings",
           "true or false": "booleans", "any value": "values"}


def _describe(spot: _Spot | None, *, plural: bool = False, finite: bool = False) -> str:
    """A plain-words description of what fits ``spot``: 'a number > 0', 'a list of 2 numbers'."""
    if spot is None:
        return "values" if plural else "a valid value"
    tp = spot.tp
    text: str
    if tp is float or tp is int:
        kind = ("a finite number" if finite else "a number") if tp is float else "an integer"
        text = kind + _bounds(spot.meta)
        if plural:
            text = text.replace("a finite number", "finite numbers").replace("a number", "numbers")
            text = text.replace("an integer", "integers")
            return text
    elif tp is bool:
        text = "true or false"
    elif tp is str:
        text = "a string"
    elif typing.get_origin(tp) is Literal:
        text = "one of: " + ", ".join(str(a) for a in typing.get_args(tp))
        if plural:
            return "values, each " + text
    elif _union_models(tp):
        tags = [t for t in (_tag_of(m) for m in _union_models(tp)) if t]
        text = "a mapping with shape: " + ", ".join(tags) if tags else "a mapping"
        if plural:
            return "mappings, each with shape: " + ", ".join(tags)
    elif _is_model(tp):
        keys = _user_keys(tp)
        shown = ", ".join(keys[:8]) + (", ..." if len(keys) > 8 else "")
        text = f"a mapping with keys: {shown}"
        if plural:
            return f"mappings with keys: {shown}"
    elif typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            text = f"a list of {_describe(_spot(args[0]), plural=True)}"
        else:
            items = {_describe(_spot(a), plural=True) for a in args}
            what = items.pop() if len(items) == 1 else "items"
            text = f"a list of {len(args)} {what}"
        if plural:
            return "lists" + text[len("a list"):]
    elif typing.get_origin(tp) is list:
        text = f"a list of {_describe(_spot(typing.get_args(tp)[0]), plural=True)}"
        lo = next((m.min_length for m in spot.meta if getattr(m, "min_length", None)), None)
        hi = next((m.max_length for m in spot.meta if getattr(m, "max_length", None)), None)
        sizes = [f"at least {lo}" if lo else "", f"at most {hi}" if hi else ""]
        if lo or hi:
            text += f" ({', '.join(x for x in sizes if x)} items)"
        if plural:
            return "lists" + text[len("a list"):]
    elif typing.get_origin(tp) is dict:
        text = "a mapping"
    elif tp is Any:
        text = "any value"
    else:
        text = "a valid value"
    if plural:
        return _PLURAL.get(text, text)
    return text + (" or null" if spot.optional else "")


def _non_finite(value: Any) -> bool:
    try:
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        return number and not math.isfinite(float(value))
    except OverflowError:
        return True


_PATTERNS = {r"^[a-z][a-z0-9_]*$": "a lowercase name such as 'orca' (letters, digits, underscores; "
                                   "starting with a letter)"}


def _expected(err: dict[str, Any], parent: _Spot | None, leaf: _Spot | None, key: Any) -> str:
    """Translate one pydantic error into the plain words of what was expected."""
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "missing":
        return f"{_describe(leaf)} (a required key)"
    if kind == "extra_forbidden":
        known = _user_keys(parent.tp) if parent is not None and _is_model(parent.tp) else []
        close = difflib.get_close_matches(str(key), known, n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"no such key{hint} (known keys: {', '.join(known)})" if known else f"no such key{hint}"
    if kind == "jppd_problem":
        return str(ctx.get("expected", err["msg"]))
    if kind == "invalid_key":
        return "keys that are strings (quote a number used as a key: '1':)"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        tags = re.findall(r"'([^']*)'", str(ctx.get("expected_tags", "")))
        if not tags and leaf is not None:
            tags = [t for t in (_tag_of(m) for m in _union_models(leaf.tp)) if t]
        return "one of: " + ", ".join(tags)
    if kind == "literal_error":
        if leaf is not None and typing.get_origin(leaf.tp) is Literal:
            return _describe(_Spot(leaf.tp))
        choices = re.findall(r"'([^']*)'", str(ctx.get("expected", "")))
        return "one of: " + ", ".join(choices) if choices else str(err["msg"])
    if kind == "string_too_short":
        n = ctx.get("min_length", 1)
        return "a non-empty string" if n == 1 else f"a string of at least {n} characters"
    if kind == "string_too_long":
        return f"a string of at most {ctx.get('max_length')} characters"
    if kind == "string_pattern_mismatch":
        pattern = str(ctx.get("pattern", ""))
        return _PATTERNS.get(pattern, f"a string matching {pattern}")
    if kind in ("too_short", "too_long") and leaf is not None and typing.get_origin(leaf.tp) is tuple:
        return _describe(_Spot(leaf.tp))
    if kind == "too_short":
        return f"a list of at least {_count(ctx.get('min_length', 0), 'item')}"
    if kind == "too_long":
        return f"a list of at most {_count(ctx.get('max_length', 0), 'item')}"
    if leaf is not None and leaf.tp is not Any and (
        kind.endswith(("_type", "_parsing", "_from_float", "_parsing_size"))
        or kind.startswith(("greater", "less", "finite"))
        or kind in ("model_attributes_type", "multiple_of")
    ):
        return _describe(leaf, finite=_non_finite(value) or kind == "finite_number")
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}
        op = op[kind]
        bound = next(iter(ctx.values()), "?")
        return f"a {'finite ' if _non_finite(value) else ''}number {op} {_num(bound)}"
    if kind == "finite_number":
        return "a finite number"
    msg = str(err.get("msg", "a valid value"))
    for prefix in ("Input should be ", "Value error, ", "Assertion failed, "):
        if msg.startswith(prefix):
            msg = msg[len(prefix):]
    return msg


def _found(err: dict[str, Any], key: Any) -> str:
    kind, ctx = err["type"], err.get("ctx") or {}
    if kind in ("missing", "union_tag_not_found"):
        return "nothing"
    if kind in ("extra_forbidden", "invalid_key"):
        return f"{'unknown ' if kind == 'extra_forbidden' else ''}key {_short(key)}"
    if kind == "union_tag_invalid":
        return _short(ctx.get("tag"))
    if kind == "jppd_problem" and "found" in ctx:
        return _short(ctx["found"])
    return _short(err.get("input"))


def _origin(path: Sequence[Any], lines: _Lines, overrides: _Origins) -> str:
    """Where a key path's value came from: ``(from --set ...)`` or ``(line N)`` of its nearest key."""
    for n in range(len(path), 0, -1):
        if tuple(path[:n]) in overrides:
            return f" (from --set {_clip(overrides[tuple(path[:n])], 80)})"
    for n in range(len(path), 0, -1):
        if tuple(path[:n]) in lines:
            return f" (line {lines[tuple(path[:n])]})"
    return ""


def _lookup(data: Any, path: Sequence[Any]) -> Any:
    for key in path:
        try:
            data = data[key]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _translate(err: dict[str, Any], data: Any, lines: _Lines,
               overrides: _Origins) -> _Problem:
    loc = list(err.get("loc", ()))
    ctx = err.get("ctx") or {}
    if err["type"] == "jppd_problem" and ctx.get("key"):
        key = ctx["key"]  # a cross-section check (Scenario level) names a dotted path
        loc.extend(key.split(".") if isinstance(key, str) else [key])
    if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
        loc.append(str(ctx.get("discriminator", "shape")).strip("'"))
    path, parent, leaf = _walk(loc)
    key = path[-1] if path else None
    if err["type"] == "missing" and parent is not None and typing.get_origin(parent.tp) is tuple:
        # A short list: report the list, not the missing position.
        where = path[:-1]
        return _Problem(_path_text(where), _short(_lookup(data, where)) + _origin(where, lines, overrides),
                        _describe(_Spot(parent.tp)))
    if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
        leaf = parent  # the union itself: its tags are the expectation
    found = _found(err, key) + _origin(path, lines, overrides)
    return _Problem(_path_text(path), found, _expected(err, parent, leaf, key))


def _summarise(name: str, problems: Sequence[_Problem]) -> list[str]:
    lines: list[str] = []
    for p in problems:
        text = p.line(name)
        if text not in lines:
            lines.append(text)
    if len(lines) > MAX_PROBLEMS_SHOWN:
        rest = len(lines) - MAX_PROBLEMS_SHOWN
        lines = lines[:MAX_PROBLEMS_SHOWN] + [f"... and {_count(rest, 'more problem')}"]
    return lines


# -------------------------------------------------------------------------------------- overrides
_OVERRIDE_FORM = "KEY.PATH=VALUE, e.g. robot.max_speed=1.2 or participants.populations.0.count=3"


def _apply_override(data: dict[str, Any], item: str, origins: _Origins) -> None:
    """Apply one ``a.b.c=VALUE`` override to ``data`` in place, checking the path against the schema.

    Raises:
        _Problem: a malformed override, a key the schema does not have, an index out of range, or
            a VALUE that is not safe YAML.
    """
    where = f"--set {_clip(item, 80)}" if isinstance(item, str) else "--set"
    if not isinstance(item, str) or "=" not in item:
        raise _Problem(where, f"{_short(item)} without '='", _OVERRIDE_FORM)
    dotted, _, raw = item.partition("=")
    segs = dotted.strip().split(".")
    if not dotted.strip() or any(not s.strip() for s in segs):
        raise _Problem(where, f"the key path {_short(dotted)}", _OVERRIDE_FORM)
    segs = [s.strip() for s in segs]
    try:
        value, _, _ = _parse_yaml(raw)
    except _Problem as p:
        raise _Problem(where, f"a VALUE that is not plain YAML: {p.found}", p.expected) from None

    spot: _Spot | None = _Spot(Scenario)
    cur: Any = data
    path: list[Any] = []
    for i, seg in enumerate(segs):
        last = i == len(segs) - 1
        here = _path_text(path)
        list_mode = typing.get_origin(spot.tp) in (list, tuple) if spot is not None else False
        if list_mode or (spot is not None and spot.tp is Any and isinstance(cur, list)):
            if not seg.isdigit():
                raise _Problem(where, f"{seg!r} where {here} takes a list index", "an index such as 0")
            key: Any = int(seg)
            size = len(cur) if isinstance(cur, list) else 0
            if not isinstance(cur, list) or key > size or (key == size and not last):
                span = f"an index from 0 to {size - 1}" if size else "no index: the list is empty"
                raise _Problem(where, f"index {key} but {here} has {_count(size, 'item')}",
                               f"{span}; or set the whole list, e.g. {here}=[...]")
            nxt = _step(spot, key, cur[key] if key < size else None)
        else:
            key = seg
            nxt = _step(spot, seg, cur) if spot is not None else _ANY
            inside = f" in {here}" if path else ""
            if nxt is None and spot is not None and _is_model(spot.tp):
                known = _user_keys(spot.tp)
                close = difflib.get_close_matches(seg, known, n=1, cutoff=0.6)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise _Problem(where, f"unknown key {seg!r}{inside}",
                               f"no such key{hint} (known keys: {', '.join(known)})")
            if nxt is None and spot is not None and _union_models(spot.tp):
                raise _Problem(where, f"unknown key {seg!r}{inside}", "a key that its shape has")
            if nxt is None:
                raise _Problem(where, f"key {seg!r} below {here}, which is {_describe(spot)}",
                               f"a key path that ends at {here}, e.g. {here}=VALUE")
            if isinstance(cur, dict) and spot is not None and _is_model(spot.tp):
                hit = _model_field(spot.tp, seg)
                if hit is not None:  # keep the spelling the file used (class vs participant_class)
                    key = next((k for k in (hit[0], hit[1].alias) if k and k != seg and k in cur), seg)
            if not isinstance(cur, dict):
                raise _Problem(where, f"{_short(cur)} at {here}", f"a mapping at {here} to set {seg!r} in")
        path.append(key)
        if last:
            if isinstance(cur, list) and key == len(cur):
                cur.append(value)
            else:
                cur[key] = value
            origins[tuple(path)] = item
            return
        child = cur[key] if (isinstance(cur, list) or key in cur) else None
        if child is None:
            if nxt is not None and (typing.get_origin(nxt.tp) in (list, tuple)):
                raise _Problem(where, f"no list at {_path_text(path)} to index into",
                               f"set the whole list, e.g. {_path_text(path)}=[...]")
            child = cur[key] = _seed(spot, key)
        spot, cur = nxt, child


def _seed(spot: _Spot | None, key: Any) -> dict[str, Any]:
    """A new mapping for an override below a key the file leaves out: the key's default, if a model.

    So ``stack.planner.params.horizon=10`` tunes the default planner instead of dropping its type.
    """
    hit = _model_field(spot.tp, key) if spot is not None and _is_model(spot.tp) else None
    if hit is not None:
        default = hit[1].get_default(call_default_factory=True)
        if isinstance(default, BaseModel):
            return default.model_dump(mode="json", by_alias=True)
    return {}


# ----------------------------------------------------------------------------------------- public
def load_scenario(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> Scenario:
    """Load, override and validate a scenario file.

    Args:
        path: the scenario YAML file; its name, as given, starts every problem line.
        overrides: ``--set`` items ``a.b.c=VALUE``; VALUE is parsed as safe YAML (``1.2``,
            ``[1, 4]``, ``{fixed: [1, 4]}``, ``.nan``); list items by index
            (``participants.populations.0.count=3``); an index one past the end appends.
    Returns:
        The validated, frozen ``Scenario``.
    Raises:
        ConfigError: every problem as one line ``FILE: key.path: found X (line N); expected Y``,
            the first ``MAX_PROBLEMS_SHOWN`` then ``... and N more problems``; geometry outside
            the world and unreachable robot starts or goals (``scenario_geometry``) included.
    """
    name = os.fspath(path)
    if isinstance(overrides, str):  # one override given bare, not a list of one
        overrides = [overrides]
    try:
        data, lines = _load_mapping(name)
    except _Problem as p:
        raise ConfigError([p.line(name)]) from None
    origins: _Origins = {}
    problems: list[_Problem] = []
    for item in overrides:
        try:
            _apply_override(data, item, origins)
        except _Problem as p:
            problems.append(p)
    if problems:
        raise ConfigError(_summarise(name, problems))
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as err:
        found = []
        for e in err.errors(include_url=False):
            try:
                found.append(_translate(e, data, lines, origins))
            except Exception:  # never lose a problem to a bug in the wording
                where = _path_text(e.get("loc", ()))
                found.append(_Problem(where, _short(e.get("input")), str(e.get("msg"))))
        raise ConfigError(_summarise(name, found)) from None
    except (RecursionError, MemoryError, ValueError, TypeError, OverflowError) as err:
        problem = _Problem("(top level)", f"a value the schema could not check ({type(err).__name__})",
                           "plain numbers, strings, lists and mappings")
        raise ConfigError([problem.line(name)]) from None
    # geometry the schema accepts but no episode can use (outside the world, unreachable goals)
    from jppd_core.scenario_geometry import geometry_problems

    bad = [_Problem(_path_text(path), found + _origin(path, lines, origins), expected)
           for path, found, expected in geometry_problems(scenario)]
    if bad:
        raise ConfigError(_summarise(name, bad))
    return scenario


def validate_file(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> list[str]:
    """Check a scenario file without raising for anything wrong in it.

    Args:
        path: the scenario YAML file.
        overrides: ``--set`` items, as for ``load_scenario``.
    Returns:
        The problem lines (``FILE: key.path: found X; expected Y``); empty when the file is valid.
    """
    try:
        load_scenario(path, overrides)
    except ConfigError as err:
        return list(err.lines)
    return []


_USAGE = "usage: jppd validate [--set KEY.PATH=VALUE]... [--traceback] FILE..."


def main_validate(argv: Sequence[str]) -> int:
    """Command line ``jppd validate``: check scenario files, one problem per line on stderr.

    Args:
        argv: file names, ``--set KEY=VALUE`` (or ``--set=KEY=VALUE``) overrides applied to every
            file, and ``--traceback`` to show the traceback of an internal error.
    Returns:
        0 when every file is valid (``FILE: ok`` on stdout), 2 when any file has a problem or the
        arguments are wrong, 1 on an internal error (a bug in jppd, reported in one line).
    """
    files: list[str] = []
    overrides: list[str] = []
    show_traceback = False
    args = list(argv)
    while args:
        arg = args.pop(0)
        if arg == "--set":
            if not args:
                print(f"jppd validate: --set needs KEY.PATH=VALUE\n{_USAGE}", file=sys.stderr)
                return 2
            overrides.append(args.pop(0))
        elif arg.startswith("--set="):
            overrides.append(arg[len("--set="):])
        elif arg == "--traceback":
            show_traceback = True
        elif arg in ("-h", "--help"):
            print(_USAGE)
            return 0
        elif arg == "--":
            files.extend(args)
            args = []
        elif arg.startswith("-") and arg != "-":
            print(f"jppd validate: unknown option {arg!r}\n{_USAGE}", file=sys.stderr)
            return 2
        else:
            files.append(arg)
    if not files:
        print(f"jppd validate: no scenario file given\n{_USAGE}", file=sys.stderr)
        return 2
    status = 0
    for file in files:
        try:
            lines = validate_file(file, overrides)
        except Exception as err:  # a bug in jppd, not in the file: one line unless asked
            if show_traceback:
                raise
            print(f"{file}: internal error {type(err).__name__}: {_short(str(err))} "
                  f"(a bug in jppd; rerun with --traceback and report it)", file=sys.stderr)
            status = max(status, 1)
            continue
        if lines:
            print("\n".join(lines), file=sys.stderr)
            status = 2
        else:
            print(f"{file}: ok")
    return status
