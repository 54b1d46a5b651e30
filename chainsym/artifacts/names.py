"""The names chainsym writes under a cache root, and the root's tag.

A root holds ``<spec-name>/<key12>/`` entries, build folders ``.tmp-<key12>-<pid>-<hex6>``,
replaced entries ``.old-<key12>-<hex6>``, build locks ``.lock-<key12>`` and a standard
``CACHEDIR.TAG`` that marks it as chainsym's (prune works only in a root so marked). An
entry holds only the files named in ``OWN_FILES``.
"""

from __future__ import annotations

import contextlib
import os
import re
import stat
import uuid
from pathlib import Path

from ..model.vocabulary import LAW_TAGS

C_SOURCES = Path(__file__).resolve().parent.parent / "codegen" / "c"
DRIVER = C_SOURCES / "driver.c"
KERNEL_COMMON = C_SOURCES / "kernel_common.h"
GEN_C = "chainsym_gen.c"
GEN_H = "chainsym_gen.h"
LIB = "libchainsym.so"
VM_FILE = "functions.casadi"
#: every law's closed-loop function (the stiffness checks), serialised for both backends
CHECKS_FILE = "closed_loop.casadi"
MANIFEST = "manifest.json"
MANIFEST_PART = "manifest.json.part"
TAG = "CACHEDIR.TAG"
TAG_SIGNATURE = "Signature: 8a477f597d28d172789f06886806bc55"
TAG_TEXT = (TAG_SIGNATURE + "\n# This file is a cache directory tag created by chainsym: this "
            "folder holds chainsym's build cache (chainsym generate, chainsym prune).\n")
SPEC_DIR_RE = re.compile(r"[a-z0-9_-]{1,64}")
KEY_RE = re.compile(r"[0-9a-f]{12}")
TMP_RE = re.compile(r"\.tmp-([0-9a-f]{12})-[0-9]+-[0-9a-f]{6}")
OLD_RE = re.compile(r"\.old-([0-9a-f]{12})-[0-9a-f]{6}")
LOCK_RE = re.compile(r"\.lock-([0-9a-f]{12})")


def kernel_file(law: str) -> str:
    """The C source of one law's kernels in a compiled entry."""
    return f"kernel_{LAW_TAGS[law]}.c"


#: the file names chainsym writes into an entry (or its temporary build folder)
_SOURCES = {GEN_C, GEN_H, DRIVER.name, KERNEL_COMMON.name, *(kernel_file(law) for law in LAW_TAGS)}
OWN_FILES = frozenset(_SOURCES | {LIB, VM_FILE, CHECKS_FILE, MANIFEST, MANIFEST_PART}
                      | {n[:-2] + ".o" for n in _SOURCES if n.endswith(".c")})


def default_root() -> Path:
    """$CHAINSYM_GENERATED, or generated/ when it is unset or empty."""
    return Path(os.environ.get("CHAINSYM_GENERATED") or "generated")


def is_regular(path: Path) -> bool:
    """A regular file, not a symbolic link to one."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def is_real_dir(path: Path) -> bool:
    """A folder, not a symbolic link to one."""
    try:
        return stat.S_ISDIR(os.lstat(path).st_mode)
    except OSError:
        return False


def is_tagged(root: Path) -> bool:
    """True when ``root`` holds a CACHEDIR.TAG written by chainsym."""
    tag = Path(root) / TAG
    if not is_regular(tag):
        return False
    try:
        with open(tag, "rb") as fh:
            head = fh.read(4096).decode("utf-8", "replace")
    except OSError:
        return False
    return head.startswith(TAG_SIGNATURE) and "created by chainsym" in head


def tag_root(root: Path) -> None:
    """Mark ``root`` as chainsym's cache root (a CACHEDIR.TAG, which backup tools also
    honour); an existing CACHEDIR.TAG is left as it is."""
    tag = Path(root) / TAG
    if os.path.lexists(tag):
        return
    part = Path(root) / f".{TAG}.{os.getpid()}-{uuid.uuid4().hex[:6]}"
    try:
        with open(part, "x") as fh:
            fh.write(TAG_TEXT)
        os.replace(part, tag)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(part)
        raise
