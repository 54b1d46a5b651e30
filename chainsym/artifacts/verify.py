"""Checking a built artifact without trusting it.

``elf_problem`` reads a compiled library's headers so that a truncated one is never mapped
(it would crash the process); ``verify`` loads an entry's artifact and compares it with its
manifest. ``brief`` and ``import_casadi`` give the one-line messages of what goes wrong.
"""

from __future__ import annotations

import ctypes
import os
import re
import struct
from pathlib import Path

from ..errors import BuildError
from .manifest import FunctionInfo, Manifest
from .names import LIB, VM_FILE


def brief(exc: BaseException) -> str:
    """One informative line of an exception's message (CasADi's start with an assertion
    location line, then the reason)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    lines = [ln for ln in lines if not re.search(r"Assertion .* failed:?$", ln)] or lines
    line = lines[0] if lines else type(exc).__name__
    return line if len(line) <= 200 else line[:197] + "..."


def import_casadi():
    """The casadi module, or a one-line BuildError when it cannot be imported (not
    installed, broken, or shadowed by another folder named casadi)."""
    try:
        import casadi
        return casadi
    except Exception as exc:            # a broken install raises anything from its __init__
        where = ""
        try:
            import importlib.util
            spec = importlib.util.find_spec("casadi")
            if spec is not None and spec.origin:
                where = f" (found at {Path(spec.origin).parent})"
        except Exception:
            pass
        raise BuildError(f"CasADi cannot be imported{where}: {type(exc).__name__}: {brief(exc)}",
                         "reinstall it (pip install --force-reinstall casadi), or remove the "
                         "folder named casadi that shadows it on PYTHONPATH") from exc


def elf_problem(lib: Path) -> str | None:
    """What makes ``lib`` unsafe to load, checked without loading it: not an ELF file, or
    a header, program header or segment beyond the end of the file (a truncated library
    would crash the process that maps it). None when it looks whole."""
    try:
        size = os.stat(lib).st_size
        with open(lib, "rb") as fh:
            head = fh.read(64)
            if head[:4] != b"\x7fELF":
                return "not a shared library (no ELF header)"
            if len(head) < 6 or (head[4] == 2 and len(head) < 64):
                return "truncated (its header is incomplete)"
            if head[4] != 2 or head[5] != 1:
                return None               # not 64-bit little-endian: left to the loader
            phoff, shoff = struct.unpack_from("<QQ", head, 0x20)
            phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", head, 0x36)
            if phoff + phnum * phentsize > size or shoff + shnum * shentsize > size:
                return f"truncated ({size} bytes: its headers lie beyond the end)"
            fh.seek(phoff)
            table = fh.read(phnum * phentsize)
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    except struct.error:
        return "truncated (its header is incomplete)"
    for i in range(phnum):
        p_type, = struct.unpack_from("<I", table, i * phentsize)
        p_offset, = struct.unpack_from("<Q", table, i * phentsize + 8)
        p_filesz, = struct.unpack_from("<Q", table, i * phentsize + 32)
        if p_type == 1 and p_offset + p_filesz > size:          # PT_LOAD
            return f"truncated ({size} bytes: a segment ends at byte {p_offset + p_filesz})"
    return None


def verify_library(path: Path, manifest: Manifest, external: bool) -> str | None:
    """``verify`` of a compiled entry: the library loads with ctypes, every law's ``_info``
    sizes match the manifest's layouts, every emitted function's symbols are present and,
    with ``external``, each function loads through casadi.external."""
    from ..codegen import abi
    lib = path / LIB
    problem = elf_problem(lib)
    if problem:
        return f"{lib} does not load: {problem}"
    try:
        handle = ctypes.CDLL(os.fspath(lib))
    except OSError as exc:
        return f"{lib} does not load: {brief(exc).replace(f'{lib}: ', '')}"
    for law, kern in manifest.kernels.items():
        for sym in kern.symbols:
            if not hasattr(handle, sym):
                return f"{lib} lacks the symbol {sym}"
        problem = abi.info_problem(handle, law, manifest.layout(law), kern)
        if problem:
            return f"{lib}: {problem}"
    for name, info in manifest.functions.items():
        for sym in (info.symbol, info.symbol + "_n_in", info.symbol + "_n_out"):
            if not hasattr(handle, sym):
                return f"{lib} lacks the symbol {sym}"
    if external:
        ca = import_casadi()
        for name, info in manifest.functions.items():
            try:
                f = ca.external(info.symbol, os.fspath(lib))
            except RuntimeError as exc:
                return f"{lib}: function {name} does not load: {brief(exc)}"
            problem = _compare(f, name, info)
            if problem:
                return f"{lib}: {problem}"
    return None


def verify_serialised(path: Path, manifest: Manifest) -> str | None:
    """``verify`` of an interpreter entry: the functions deserialise in the manifest's
    order, with its names and numbers of inputs and outputs, and nothing follows them."""
    ca = import_casadi()
    vm = path / VM_FILE
    try:
        de = ca.FileDeserializer(os.fspath(vm))
        for name in manifest.function_order:
            f = de.unpack()
            problem = _compare(f, name, manifest.function(name))
            if problem:
                return f"{vm}: {problem}"
    except RuntimeError as exc:
        return f"{vm} does not deserialise: {brief(exc)}"
    try:
        de.unpack()
    except RuntimeError:
        return None                   # the end of the file, as expected
    return f"{vm} holds more functions than the manifest lists"


def _compare(f, name: str, info: FunctionInfo) -> str | None:
    if f.name() != info.symbol:
        return f"function {name} is named {f.name()}, the manifest says {info.symbol}"
    if f.n_in() != len(info.inputs) or f.n_out() != len(info.outputs):
        return (f"function {name} has {f.n_in()} inputs and {f.n_out()} outputs, the "
                f"manifest says {len(info.inputs)} and {len(info.outputs)}")
    return None
