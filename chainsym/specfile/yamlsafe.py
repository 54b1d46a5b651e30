"""Safe YAML reading with line numbers.

The document is composed into PyYAML's node tree with a ``SafeLoader`` subclass (so no tag
can ever build an object) and converted here into plain Python values: ``dict`` (string or
scalar keys), ``list``, ``str``, ``int``, ``float``, ``bool`` and ``None``. While converting,
the 1-based line of every YAML path (``model.kinematics.X``, ``team.agents[2].q0``) is
recorded, so later stages can point at the offending line.

Scalars follow the YAML 1.2 core schema: only ``true``/``false`` are booleans (``on``,
``no``, ``y`` stay strings), ``1e-3`` is a float, there are no sexagesimal integers and no
implicit timestamps. Only the standard tags ``!!str !!int !!float !!bool !!null !!seq
!!map`` are accepted; merge keys (``<<``) are refused. Aliases are expanded, but the number
of nodes visited inside alias expansions is capped (billion-laughs protection).
"""

from __future__ import annotations

import math
import os
import re
import stat
from dataclasses import dataclass, field
from typing import Any, Mapping

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from ..errors import SpecError

#: Largest spec file accepted, in bytes.
MAX_BYTES = 2 * 1024 * 1024
#: Most nodes that may be visited while expanding aliases.
MAX_ALIAS_NODES = 100_000
#: Deepest nesting of mappings and sequences.
MAX_DEPTH = 200

_TAG = "tag:yaml.org,2002:"
_NULL, _BOOL, _INT, _FLOAT, _STR = (_TAG + s for s in ("null", "bool", "int", "float", "str"))
_SEQ, _MAP = _TAG + "seq", _TAG + "map"
_ALLOWED_TAGS = {_NULL, _BOOL, _INT, _FLOAT, _STR, _SEQ, _MAP}

# \Z, not $: "$" also matches before a trailing newline (!!bool "true\n" would be true).
_NULL_RE = re.compile(r"^(?:~|null|Null|NULL|)\Z")
_BOOL_RE = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)\Z")
_INT_RE = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)\Z")
_FLOAT_RE = re.compile(
    r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))\Z"
)


#: libyaml's parser where PyYAML was built with it (about 4x faster on a large spec, and its
#: nesting limit applies before any Python recursion), else PyYAML's own
_BASE = getattr(yaml, "CSafeLoader", None) or yaml.SafeLoader


class _SpecLoader(_BASE):
    """A safe loader with YAML 1.2 core-schema scalar resolution and no implicit timestamps
    (the resolvers below replace the base's; composing only, nothing is constructed)."""

    yaml_implicit_resolvers: dict = {}


_SpecLoader.add_implicit_resolver(_NULL, _NULL_RE, list("~nN") + [""])
_SpecLoader.add_implicit_resolver(_BOOL, _BOOL_RE, list("tTfF"))
_SpecLoader.add_implicit_resolver(_INT, _INT_RE, list("-+0123456789"))
_SpecLoader.add_implicit_resolver(_FLOAT, _FLOAT_RE, list("-+0123456789."))
# Merge keys are resolved so they can be refused explicitly, not silently kept as "<<".
_SpecLoader.add_implicit_resolver(_TAG + "merge", re.compile(r"^<<\Z"), ["<"])


@dataclass(frozen=True)
class Located:
    """Plain data plus the 1-based line of every YAML path in it."""

    data: Any
    lines: Mapping[str, int] = field(default_factory=dict)

    def line(self, path: str) -> int | None:
        """Line of ``path``, or of its nearest recorded ancestor (None if unknown)."""
        while True:
            if path in self.lines:
                return self.lines[path]
            if not path:
                return None
            path = parent_path(path)


def child_path(path: str, key: Any) -> str:
    """Path of mapping entry ``key`` below ``path``."""
    return f"{path}.{key}" if path else str(key)


def index_path(path: str, index: int) -> str:
    """Path of sequence item ``index`` below ``path``."""
    return f"{path}[{index}]"


def parent_path(path: str) -> str:
    """The enclosing path (``a.b[2]`` -> ``a.b``; ``a`` -> ``""``)."""
    cut = max(path.rfind("."), path.rfind("["))
    return path[:cut] if cut > 0 else ""


def read_yaml_file(path: str) -> Located:
    """Read and safely parse the spec file at ``path``.

    The file is opened with ``O_NONBLOCK`` (opening a FIFO without a writer would block
    forever) and checked with ``fstat`` before anything is read: only a regular file is
    accepted, or the pipe on standard input when ``path`` names it (``/dev/stdin``,
    ``/dev/fd/0``). A directory, a FIFO, a device or socket, or an unreadable file is a
    one-line ``SpecError``.
    """
    raw = _read_regular(path)
    if len(raw) > MAX_BYTES:
        raise SpecError("<file>", f"spec file {path!r} is larger than {MAX_BYTES} bytes",
                        "a spec is a short YAML file; use team.count and graph.kind for "
                        "large teams")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SpecError("<file>", f"spec file {path!r} is not valid UTF-8 ({exc.reason} at "
                        f"byte {exc.start})", "save the file as UTF-8") from None
    return read_yaml_text(text)


def _read_regular(path: str) -> bytes:
    def refuse(what: str, hint: str = "give the path of a chainsym YAML spec file"):
        return SpecError("<file>", f"cannot read spec file {path!r}: {what}", hint)

    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise refuse(exc.strerror or str(exc), "check the path and its permissions") from None
    except (ValueError, TypeError) as exc:          # e.g. a NUL byte in the path
        raise refuse(str(exc)) from None
    try:
        info = os.fstat(fd)
        mode = info.st_mode
        if stat.S_ISDIR(mode):
            raise refuse("it is a directory")
        if not stat.S_ISREG(mode):
            if not (stat.S_ISFIFO(mode) and _is_stdin(info)):
                kind = ("a FIFO (named pipe)" if stat.S_ISFIFO(mode) else
                        "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else
                        "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
                raise refuse(f"it is {kind}, not a regular file",
                             "save the spec to a file and give its path")
            if hasattr(os, "set_blocking"):
                os.set_blocking(fd, True)       # the pipe on stdin: read until its writer ends
        chunks, size = [], 0
        while size <= MAX_BYTES:
            block = os.read(fd, MAX_BYTES + 1 - size)
            if not block:
                break
            chunks.append(block)
            size += len(block)
        return b"".join(chunks)
    except OSError as exc:
        raise refuse(exc.strerror or str(exc), "check the path and its permissions") from None
    finally:
        os.close(fd)


def _is_stdin(info: os.stat_result) -> bool:
    """Whether ``info`` describes the same pipe as file descriptor 0."""
    try:
        return os.path.samestat(info, os.fstat(0))
    except OSError:
        return False


def read_yaml_text(text: str) -> Located:
    """Safely parse YAML ``text`` (one document) into a ``Located``."""
    if len(text.encode("utf-8", "surrogatepass")) > MAX_BYTES:
        raise SpecError("<file>", f"spec text is larger than {MAX_BYTES} bytes",
                        "a spec is a short YAML file; use team.count and graph.kind for "
                        "large teams")
    try:
        loader = _SpecLoader(text)
        try:
            root = loader.get_single_node()
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        problem = exc.problem or exc.context or "invalid YAML"
        if exc.context and exc.problem:
            problem = f"{exc.context}, {exc.problem}"
        raise SpecError("<yaml>", f"YAML syntax error: {problem}",
                        "check indentation, colons, brackets and quoting on this line",
                        None if mark is None else mark.line + 1) from None
    except yaml.reader.ReaderError as exc:
        raise SpecError("<yaml>", f"YAML error: {exc.reason} (character #x{exc.character:04x})",
                        "remove control characters from the file",
                        text.count("\n", 0, exc.position) + 1) from None
    except yaml.YAMLError as exc:
        raise SpecError("<yaml>", f"YAML error: {exc}", "check the file is plain YAML") from None
    except RecursionError:
        raise SpecError("<yaml>", "YAML nesting is too deep", "flatten the document") from None
    if root is None:
        return Located(None, {"": 1})
    converter = _Converter()
    data = converter.convert(root, "", 0)
    return Located(data, converter.lines)


class _Converter:
    """Turns a composed node tree into plain values, recording lines and counting aliases."""

    def __init__(self) -> None:
        self.lines: dict[str, int] = {}
        self.seen: set[int] = set()
        self.active: set[int] = set()
        self.alias_nodes = 0

    def convert(self, node: Node, path: str, depth: int) -> Any:
        self.lines.setdefault(path, node.start_mark.line + 1)
        key = id(node)
        if key in self.seen:
            self.alias_nodes += 1
            if self.alias_nodes > MAX_ALIAS_NODES:
                raise SpecError("", f"YAML aliases expand to more than {MAX_ALIAS_NODES} "
                                "nodes", "remove YAML aliases/anchors", 1)
        self.seen.add(key)
        if node.tag not in _ALLOWED_TAGS:
            raise SpecError(path, f"YAML tag {_short_tag(node.tag)!r} is not allowed",
                            "remove the tag; specs use plain YAML values only",
                            node.start_mark.line + 1)
        if isinstance(node, ScalarNode):
            return _scalar(node, path)
        if depth >= MAX_DEPTH:
            raise SpecError(path, f"YAML nesting is deeper than {MAX_DEPTH} levels",
                            "flatten the document", node.start_mark.line + 1)
        if key in self.active:
            raise SpecError(path, "recursive YAML alias", "remove YAML aliases/anchors",
                            node.start_mark.line + 1)
        self.active.add(key)
        try:
            if isinstance(node, SequenceNode):
                if node.tag != _SEQ:
                    raise _tag_mismatch(node, path)
                return [self.convert(item, index_path(path, i), depth + 1)
                        for i, item in enumerate(node.value)]
            if isinstance(node, MappingNode):
                if node.tag != _MAP:
                    raise _tag_mismatch(node, path)
                return self._mapping(node, path, depth)
            raise SpecError(path, "unsupported YAML node", None, node.start_mark.line + 1)
        finally:
            self.active.discard(key)

    def _mapping(self, node: MappingNode, path: str, depth: int) -> dict[Any, Any]:
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            line = key_node.start_mark.line + 1
            if key_node.tag == _TAG + "merge":
                raise SpecError(path, "YAML merge keys (<<) are not supported",
                                "write the entries out instead of merging an anchor", line)
            if not isinstance(key_node, ScalarNode):
                raise SpecError(path, "mapping keys must be plain names, not lists or "
                                "mappings", "use a simple key", line)
            key = self.convert(key_node, path, depth + 1)
            sub = child_path(path, key)
            if key in out:
                raise SpecError(sub, f"duplicate key {key!r}",
                                "give each key once in a mapping", line)
            self.lines[sub] = line
            out[key] = self.convert(value_node, sub, depth + 1)
            self.lines[sub] = line
        return out


def _short_tag(tag: str) -> str:
    return "!!" + tag[len(_TAG):] if tag.startswith(_TAG) else tag


def _tag_mismatch(node: Node, path: str) -> SpecError:
    return SpecError(path, f"YAML tag {_short_tag(node.tag)!r} does not fit this value",
                     "remove the tag", node.start_mark.line + 1)


def _scalar(node: ScalarNode, path: str) -> Any:
    """Convert one scalar by its (resolved or explicit) tag."""
    tag, value = node.tag, node.value
    line = node.start_mark.line + 1
    if tag == _STR:
        return value
    if tag == _NULL:
        if not _NULL_RE.match(value):
            raise SpecError(path, f"{value!r} is not a null", "remove the !!null tag", line)
        return None
    if tag == _BOOL:
        if not _BOOL_RE.match(value):
            raise SpecError(path, f"{value!r} is not a boolean", "write true or false", line)
        return value.lower() == "true"
    if tag == _INT:
        text = value
        try:
            if text.startswith("0o"):
                return int(text[2:], 8)
            if text.startswith("0x"):
                return int(text[2:], 16)
            return int(text, 10)
        except ValueError:
            raise SpecError(path, f"{value[:40]!r} is not a valid integer",
                            "write a decimal integer with fewer than 4000 digits",
                            line) from None
    if tag == _FLOAT:
        lowered = value.lower()
        if lowered in (".nan", "+.nan", "-.nan"):
            return math.nan
        if lowered in (".inf", "+.inf"):
            return math.inf
        if lowered == "-.inf":
            return -math.inf
        try:
            return float(value)
        except ValueError:
            raise SpecError(path, f"{value[:40]!r} is not a valid number",
                            "write a decimal number such as 0.5 or 1e-3", line) from None
    raise SpecError(path, f"YAML tag {_short_tag(tag)!r} is not allowed",
                    "remove the tag; specs use plain YAML values only", line)
