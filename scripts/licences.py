"""The licence of every dependency PartGrasp installs, and the ones it may not use.

    python -m scripts.licences

Walks the requirements of ``pyproject.toml`` (runtime and every extra) through
the installed packages' metadata, transitively, and prints one row per
distribution: name, version, licence and verdict. PartGrasp is Apache-2.0, so a
dependency must be permissive or weak copyleft (MPL-2.0, file-level); GPL and
AGPL, and code whose authors allow research use only, are refused. The exit
status is 1 when a refused or unclassified licence is found.
"""

from __future__ import annotations

import importlib.metadata as md
import re
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]

REFUSED_PACKAGES = {
    "gco-wrapper": "bundles GCO v3.0, licensed by its authors for research use only",
    "gco": "bindings of GCO v3.0, licensed by its authors for research use only",
    "pygco": "bindings of GCO v3.0, licensed by its authors for research use only",
    "pymaxflow": "GPL (and wraps Kolmogorov's maxflow v3, research use only)",
    "thinmaxflow": "wraps Kolmogorov's maxflow v3, research use only",
}
"""Packages whose metadata says too little: they bundle code under other terms."""

VERIFIED = {
    "embreex": "BSD-2-Clause (text in its License field)",
    "kiwisolver": "BSD-3-Clause (the Kiwi licensing terms)",
    "matplotlib": "PSF-based matplotlib licence (permissive)",
}
"""Licences read by hand where the metadata holds only a licence text."""

REFUSED = re.compile(r"\b(A?GPL|GNU (Affero )?General Public|research|non-?commercial)\b", re.I)
LESSER = re.compile(r"\b(LGPL|Lesser General Public)\b", re.I)
PERMISSIVE = re.compile(
    r"\b(MIT|BSD|Apache|PSF|Python Software Foundation|ISC|zlib|MPL|Mozilla Public|"
    r"Unlicense|0BSD|CC0|MIT-CMU|Dual License|Redistribution and use)\b", re.I)


@dataclass(frozen=True)
class Licence:
    """One installed distribution: ``verdict`` is ``ok``, ``refused`` or ``unknown``."""

    name: str
    version: str
    licence: str
    verdict: str
    reason: str = ""


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _licence_text(dist: md.Distribution) -> str:
    m = dist.metadata
    parts = [m.get("License-Expression") or "", (m.get("License") or "").split("\n")[0]]
    parts += [c.split("::")[-1].strip() for c in (m.get_all("Classifier") or [])
              if c.startswith("License ::")]
    return "; ".join(p.strip() for p in parts if p and p.strip())


def classify(name: str, text: str) -> tuple[str, str]:
    """``(verdict, reason)`` of a distribution called ``name`` with licence ``text``."""
    key = _norm(name)
    if key in REFUSED_PACKAGES:
        return "refused", REFUSED_PACKAGES[key]
    if LESSER.search(text):
        return "ok", "weak copyleft (LGPL), used as a separate library"
    if REFUSED.search(text):
        return "refused", text
    if key in VERIFIED:
        return "ok", VERIFIED[key]
    if PERMISSIVE.search(text):
        return "ok", ""
    return "unknown", "no licence the script can classify: check it and list it in VERIFIED"


def project_requirements(pyproject: Path = ROOT / "pyproject.toml") -> list[Requirement]:
    """Runtime and optional requirements of the project (every extra)."""
    cfg = tomllib.loads(pyproject.read_text())["project"]
    reqs = list(cfg.get("dependencies", []))
    for extra in cfg.get("optional-dependencies", {}).values():
        reqs += extra
    return [Requirement(r) for r in reqs]


def dependency_licences(pyproject: Path = ROOT / "pyproject.toml") -> list[Licence]:
    """Every installed distribution the project requires, transitively, with its verdict.

    Requirements whose marker does not hold here (another platform, an extra
    of a dependency that is not asked for) are not followed.
    """
    out: dict[str, Licence] = {}
    todo = project_requirements(pyproject)
    while todo:
        req = todo.pop()
        key = _norm(req.name)
        if key in out:
            continue
        try:
            dist = md.distribution(req.name)
        except md.PackageNotFoundError:
            verdict, reason = classify(req.name, "")
            out[key] = Licence(req.name, "-", "-", verdict, reason or "not installed")
            continue
        text = _licence_text(dist)
        verdict, reason = classify(dist.metadata["Name"], text)
        out[key] = Licence(dist.metadata["Name"], dist.version, text, verdict, reason)
        for r in dist.requires or []:
            sub = Requirement(r)
            if sub.marker is None or sub.marker.evaluate({"extra": ""}):
                todo.append(sub)
    return sorted(out.values(), key=lambda x: _norm(x.name))


def main() -> int:
    rows = dependency_licences()
    width = max(len(r.name) for r in rows)
    for r in rows:
        note = f"  ({r.reason})" if r.reason else ""
        print(f"{r.name:<{width}}  {r.version:<12} {r.verdict:<8} {r.licence[:60]}{note}")
    bad = [r for r in rows if r.verdict != "ok"]
    print(f"{len(rows)} distributions, {len(bad)} refused or unknown")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
