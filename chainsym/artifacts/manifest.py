"""The manifest of a cache entry: what was built, from what, and how to call it.

``manifest.json`` records the key and what it was computed from (model hash, backend,
builder, versions, compiler, flags), the emitted functions (symbol, positional inputs and
outputs, operation count), every law's layout, stage functions and compiled kernels, the
build times, the derivation's checks, a SHA-256 checksum of every file of the entry and,
last, ``manifest_sha256``: the digest of the manifest's canonical JSON without that field.

``Manifest`` is the typed record of it: ``Manifest.from_dict(d).to_dict() == d``, so the
file reads back to what was written, and the consumers use the accessors (``layout``,
``stage_functions``, ``kernel``, ``function``) instead of string keys.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Mapping

from ..codegen.layout import Layout
from ..errors import BuildError
from ..fileio import file_sha256  # noqa: F401  (the manifest's checksums; re-exported)
from .names import MANIFEST, MANIFEST_PART, is_real_dir, is_regular

FORMAT = "chainsym-manifest/1"


class ManifestError(ValueError):
    """A manifest whose digest matches but whose content is not a chainsym manifest."""


@dataclass(frozen=True)
class Port:
    """One positional input or output of an emitted function."""
    name: str
    size: int


@dataclass(frozen=True)
class FunctionInfo:
    """An emitted function: its exported symbol, inputs, outputs and operation count."""
    symbol: str
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]
    ops: int
    #: operations of one call by class (add, mul, div, libm, other), None when unknown
    counts: Mapping[str, int] | None = None

    @classmethod
    def from_dict(cls, d: Mapping) -> FunctionInfo:
        return cls(d["symbol"], tuple(Port(p["name"], p["size"]) for p in d["inputs"]),
                   tuple(Port(p["name"], p["size"]) for p in d["outputs"]), d["ops"],
                   None if d.get("counts") is None else dict(d["counts"]))

    def to_dict(self) -> dict:
        d = {"symbol": self.symbol,
             "inputs": [{"name": p.name, "size": p.size} for p in self.inputs],
             "outputs": [{"name": p.name, "size": p.size} for p in self.outputs],
             "ops": self.ops}
        if self.counts is not None:
            d["counts"] = dict(self.counts)
        return d


@dataclass(frozen=True)
class KernelInfo:
    """One law's compiled kernels: their source file, entry points and plan sizes (hoisted
    terms, the two classes of stage terms and the leader terms)."""
    source: str
    run: str
    work: str
    info: str
    nh: int
    nk1: int
    nk2: int
    nq: int

    @property
    def symbols(self) -> tuple[str, str, str]:
        return self.run, self.work, self.info

    def sizes(self) -> dict[str, int]:
        """The plan sizes the library's info entry point reports."""
        return {"nh": self.nh, "nk1": self.nk1, "nk2": self.nk2, "nq": self.nq}

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class CompilerInfo:
    """The compiler a compiled entry was built with: its path, resolved target, OpenMP."""
    path: str
    target: str
    openmp: bool


@dataclass(frozen=True)
class CheckInfo:
    """One derivation check as recorded at build time."""
    name: str
    passed: bool
    figure: str


@dataclass(frozen=True)
class Manifest:
    """The typed manifest.json of one cache entry (the module docstring lists its parts)."""
    format: str
    key: str
    spec_name: str
    model_hash: str
    backend: str
    builder: str
    versions: Mapping[str, str | None]
    compiler: CompilerInfo | None
    flags: tuple[str, ...]
    prefix: str
    function_order: tuple[str, ...]
    functions: Mapping[str, FunctionInfo]
    layouts: Mapping[str, Layout]
    stages: Mapping[str, Mapping[str, str]]
    kernels: Mapping[str, KernelInfo]
    times: Mapping[str, float]
    checks: tuple[CheckInfo, ...]
    artifacts: Mapping[str, str]
    manifest_sha256: str = ""
    #: form A: the chained transform the artifact was built from, {origin, state, input,
    #: and for a found one generator, h1, h2, growth, search_s} (str forms); None otherwise
    chained: Mapping[str, Any] | None = None

    # ---- the accessors the runtime uses --------------------------------------------------
    def _law(self, table: Mapping, law: str, what: str):
        try:
            return table[law]
        except KeyError:
            raise BuildError(f"the artifact {self.key[:12]} of spec '{self.spec_name}' has no "
                             f"{what} for the {law} law",
                             "generate the artifact of the spec being run") from None

    def layout(self, law: str) -> Layout:
        return self._law(self.layouts, law, "layout")

    def stage_functions(self, law: str) -> dict[str, str]:
        """{stage (pre, mid, post, out, gam): emitted function name} of ``law``."""
        return dict(self._law(self.stages, law, "stage functions"))

    def kernel(self, law: str) -> KernelInfo:
        return self._law(self.kernels, law, "compiled kernels")

    def function(self, name: str) -> FunctionInfo:
        return self.functions[name]

    # ---- to and from manifest.json -------------------------------------------------------
    def to_dict(self) -> dict:
        d = {
            "format": self.format, "key": self.key, "spec_name": self.spec_name,
            "model_hash": self.model_hash, "backend": self.backend, "builder": self.builder,
            "versions": dict(self.versions),
            "compiler": (None if self.compiler is None else
                         {"path": self.compiler.path, "target": self.compiler.target,
                          "openmp": self.compiler.openmp}),
            "flags": list(self.flags), "prefix": self.prefix,
            "function_order": list(self.function_order),
            "functions": {n: f.to_dict() for n, f in self.functions.items()},
            "layouts": {law: L.as_dict() for law, L in self.layouts.items()},
            "stages": {law: dict(s) for law, s in self.stages.items()},
            "kernels": {law: k.to_dict() for law, k in self.kernels.items()},
            "times": dict(self.times),
            "checks": [{"name": c.name, "passed": c.passed, "figure": c.figure}
                       for c in self.checks],
            "artifacts": dict(self.artifacts),
        }
        if self.chained is not None:
            d["chained"] = dict(self.chained)
        if self.manifest_sha256:
            d["manifest_sha256"] = self.manifest_sha256
        return d

    @classmethod
    def from_dict(cls, d: Any) -> Manifest:
        """The record of a manifest's dict; ManifestError when it is not one."""
        if not isinstance(d, dict):
            raise ManifestError("not a JSON object")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ManifestError(f"unknown fields {unknown}")
        try:
            comp = d["compiler"]
            man = cls(
                format=d["format"], key=d["key"], spec_name=d["spec_name"],
                model_hash=d["model_hash"], backend=d["backend"], builder=d["builder"],
                versions=dict(d["versions"]),
                compiler=None if comp is None else CompilerInfo(comp["path"], comp["target"],
                                                                comp["openmp"]),
                flags=tuple(d["flags"]), prefix=d["prefix"],
                function_order=tuple(d["function_order"]),
                functions={n: FunctionInfo.from_dict(f) for n, f in d["functions"].items()},
                layouts={law: Layout(**L) for law, L in d["layouts"].items()},
                stages={law: dict(s) for law, s in d["stages"].items()},
                kernels={law: KernelInfo(**k) for law, k in d["kernels"].items()},
                times=dict(d["times"]),
                checks=tuple(CheckInfo(c["name"], c["passed"], c["figure"])
                             for c in d["checks"]),
                artifacts=dict(d["artifacts"]),
                manifest_sha256=d.get("manifest_sha256", ""),
                chained=None if d.get("chained") is None else dict(d["chained"]))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ManifestError(f"{type(exc).__name__}: {exc}") from exc
        if sorted(man.function_order) != sorted(man.functions) \
                or not set(man.kernels) <= set(man.layouts) \
                or not set(man.stages) <= set(man.layouts) \
                or not all(isinstance(v, str) for v in man.artifacts.values()):
            raise ManifestError("its tables do not agree")
        return man

    def signed(self) -> Manifest:
        """This manifest with its ``manifest_sha256`` set."""
        return replace(self, manifest_sha256=digest(self.to_dict()))


def digest(manifest: Mapping) -> str:
    """SHA-256 of a manifest's canonical JSON without its own digest field."""
    body = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def write(folder: Path, manifest: Manifest) -> None:
    """Write ``folder``/manifest.json, complete or not at all (written aside, renamed)."""
    text = json.dumps(manifest.to_dict(), indent=2, sort_keys=True)
    (folder / MANIFEST_PART).write_text(text)
    os.rename(folder / MANIFEST_PART, folder / MANIFEST)


def read_signed(path: Path) -> dict | None:
    """The manifest dict of the entry folder ``path`` when it is a real folder holding a
    regular manifest.json whose digest matches, else None (any content: prune reads the
    manifests of other chainsym versions too)."""
    mf = path / MANIFEST
    if not is_real_dir(path) or not is_regular(mf):
        return None
    try:
        manifest = json.loads(mf.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) \
            or manifest.get("manifest_sha256") != digest(manifest):
        return None                       # edited, or not a manifest at all
    return manifest


def checksums_match(path: Path, artifacts: Any) -> bool:
    """True when every file named in ``artifacts`` ({name: sha256}) is a regular file in
    ``path`` with that checksum."""
    if not isinstance(artifacts, Mapping):
        return False
    for name, want in artifacts.items():
        f = path / name
        if not is_regular(f):
            return False
        try:
            if file_sha256(f) != want:
                return False
        except OSError:
            return False
    return True


def validate(path: Path, key: str) -> Manifest | None:
    """The manifest when the entry at ``path`` is a real folder (not a symbolic link),
    complete and untampered, of this format and ``key``, else None."""
    raw = read_signed(path)
    if raw is None or raw.get("format") != FORMAT or raw.get("key") != key:
        return None
    try:
        manifest = Manifest.from_dict(raw)
    except ManifestError:
        return None
    return manifest if checksums_match(path, manifest.artifacts) else None
