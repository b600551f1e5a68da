"""requirements/lock.txt agrees with pyproject.toml, and every locked package carries a hash.

`make test` and `make demo` install exactly the lock (``pip install --require-hashes --no-deps``), so a
requirement added to pyproject without `make lock` would go missing on a new machine; these checks fail
first, without resolving anything.
"""

from __future__ import annotations

import importlib.util
import re
import tomllib
from pathlib import Path
from types import ModuleType

import pytest
from packaging.requirements import Requirement

REPO = Path(__file__).resolve().parents[2]


def _lockfile() -> ModuleType:
    spec = importlib.util.spec_from_file_location("lockfile", REPO / "scripts" / "lockfile.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


lockfile = _lockfile()


def _requirements() -> list[Requirement]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    specs = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        specs.extend(extra)
    return [Requirement(spec) for spec in specs]


def test_lock_digest_matches_pyproject() -> None:
    assert lockfile.lock_digest() == lockfile.pyproject_digest(), (
        "pyproject.toml's dependencies changed since requirements/lock.txt was written: run 'make lock'"
    )


@pytest.mark.parametrize("requirement", _requirements(), ids=str)
def test_every_requirement_is_locked_within_its_range(requirement: Requirement) -> None:
    pins = lockfile.locked_pins()
    name = lockfile.canonical(requirement.name)
    assert name in pins, f"{requirement} is in pyproject.toml but not in requirements/lock.txt: run 'make lock'"
    assert requirement.specifier.contains(pins[name], prereleases=True), (
        f"lock pins {name}=={pins[name]}, outside pyproject's {requirement}: run 'make lock'"
    )


def test_every_locked_package_has_a_hash() -> None:
    text = (REPO / "requirements" / "lock.txt").read_text(encoding="utf-8")
    entries = re.split(r"\n(?=[A-Za-z0-9])", text)
    pinned = [entry for entry in entries if lockfile.PIN.match(entry)]
    assert len(pinned) == len(lockfile.locked_pins()) > 0
    unhashed = [entry.split()[0] for entry in pinned if "--hash=sha256:" not in entry]
    assert not unhashed, f"locked without a hash: {unhashed}"


def test_lock_names_no_local_index() -> None:
    # the lock must install from the registries alone: no machine-specific index or find-links lines
    text = (REPO / "requirements" / "lock.txt").read_text(encoding="utf-8")
    assert not re.search(r"^--(extra-)?index-url|^--find-links|file://", text, re.MULTILINE)


def test_pyproject_digest_sees_a_changed_extra(tmp_path: Path) -> None:
    edited = tmp_path / "pyproject.toml"
    original = (REPO / "pyproject.toml").read_text(encoding="utf-8")
    edited.write_text(original.replace('"gtsam>=4.2"', '"gtsam>=4.3"'), encoding="utf-8")
    assert original != edited.read_text(encoding="utf-8")
    assert lockfile.pyproject_digest(edited) != lockfile.pyproject_digest()


def test_torch_is_the_cpu_build_without_cuda_packages() -> None:
    # the CUDA build and its nvidia-* wheels need several GB more than a new machine's disk may hold
    pins = lockfile.locked_pins()
    assert pins["torch"].endswith("+cpu"), f"lock pins torch=={pins['torch']}: the CPU build is wanted"
    cuda = sorted(name for name in pins if name.startswith("nvidia-") or name == "triton")
    assert not cuda, f"CUDA packages in the lock: {cuda}"
    assert lockfile.local_pins() == {"torch": pins["torch"]}


def test_a_missing_local_wheel_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lock = tmp_path / "lock.txt"
    pins = "numpy==2.3.1 \\\n    --hash=sha256:00\ntorch==2.13.0+cpu \\\n    --hash=sha256:11\n"
    lock.write_text(pins, encoding="utf-8")
    folder = tmp_path / "wheels"
    assert lockfile.missing_wheels(folder, lock) == ["torch==2.13.0+cpu"]  # no folder at all
    folder.mkdir()
    (folder / "torch-2.13.0-cp311-cp311-manylinux_2_28_x86_64.whl").touch()  # the CUDA build's name: not it
    assert lockfile.missing_wheels(folder, lock) == ["torch==2.13.0+cpu"]
    (folder / "torch-2.13.0+cpu-cp311-cp311-manylinux_2_28_x86_64.whl").touch()
    assert lockfile.missing_wheels(folder, lock) == []
    assert lockfile.wheels(tmp_path / "nowhere") == 1
    err = capsys.readouterr().err
    assert "torch==2.13.0+cpu" in err and "LOCAL_WHEELS" in err and len(err.strip().splitlines()) == 1
