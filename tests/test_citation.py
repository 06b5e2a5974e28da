"""CITATION.cff stays true to the package it describes."""

import pathlib
import tomllib

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _citation() -> dict:
    return yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))


def test_the_citation_names_the_packages_version_and_license():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    citation = _citation()
    assert citation["cff-version"] == "1.2.0"
    assert str(citation["version"]) == project["version"]
    assert citation["license"] == project["license"]
    assert citation["type"] == "software" and citation["authors"]


def test_the_citation_references_the_paper_the_readme_names():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    (paper,) = [ref for ref in _citation()["references"] if ref["type"] == "article"]
    assert f'"{paper["title"]}"' in readme
    assert all(author["family-names"] and author["given-names"] for author in paper["authors"])
