"""Every dependency's licence allows what PartGrasp's Apache-2.0 licence promises."""

from __future__ import annotations

from pathlib import Path

from scripts import licences


def test_no_dependency_is_gpl_or_research_only():
    rows = licences.dependency_licences()
    names = {r.name.lower() for r in rows}
    assert {"numpy", "scipy", "trimesh", "fastapi"} <= names  # the walk reaches the project's
    bad = [f"{r.name} {r.version}: {r.verdict} ({r.reason or r.licence})" for r in rows
           if r.verdict != "ok"]
    assert not bad, "dependencies PartGrasp may not ship with:\n" + "\n".join(bad)


def test_the_graph_cut_libraries_that_were_replaced_are_refused():
    assert licences.classify("gco-wrapper", "MIT")[0] == "refused"  # its metadata says MIT
    assert licences.classify("PyMaxflow", "GPL")[0] == "refused"
    assert licences.classify("somepkg", "GNU General Public License v3 (GPLv3)")[0] == "refused"
    assert licences.classify("somepkg", "AGPL-3.0-only")[0] == "refused"
    assert licences.classify("somepkg", "free for research use only")[0] == "refused"
    assert licences.classify("somepkg", "LGPL-2.1")[0] == "ok"
    assert licences.classify("somepkg", "BSD-3-Clause")[0] == "ok"
    assert licences.classify("somepkg", "Proprietary")[0] == "unknown"


def test_a_gpl_requirement_in_the_project_file_is_caught(tmp_path: Path):
    (tmp_path / "pyproject.toml").write_text(
        '[project]\nname = "x"\ndependencies = ["numpy", "PyMaxflow==1.3.2"]\n')
    rows = {r.name.lower(): r for r in licences.dependency_licences(tmp_path / "pyproject.toml")}
    assert rows["pymaxflow"].verdict == "refused"
    assert rows["numpy"].verdict == "ok"
