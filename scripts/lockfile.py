#!/usr/bin/env python3
"""The lock file requirements/lock.txt: refresh it from pyproject.toml, or check an install against it.

    scripts/lockfile.py refresh PIP_COMPILE [PACKAGE ...]
                                              re-resolve every dependency of every extra (pip-compile, with hashes);
                                              with PACKAGEs, keep every other pin and move only those (and what
                                              their new versions need)
    scripts/lockfile.py check PYTHON          print the locked versions and fail where PYTHON's install differs
    scripts/lockfile.py wheels FOLDER         fail, naming them, where pins that no registry serves (a local version
                                              label, such as torch's +cpu build) have no wheel in FOLDER

The lock carries a digest of pyproject's dependency tables, so a test can tell when the two disagree without
resolving anything (tests/repo/test_lock.py). Standard library only: it runs before any install.
"""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = ROOT / "pyproject.toml"
LOCK = ROOT / "requirements" / "lock.txt"
DIGEST_PREFIX = "# pyproject-digest: "
# the lock is resolved for this interpreter and platform; the README says so
LOCKED_PYTHON = "3.11"
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def pyproject_digest(pyproject: Path = PYPROJECT) -> str:
    """SHA-256 of what the lock is resolved from: requires-python, dependencies and every extra."""
    project = tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]
    table = {
        "requires-python": project.get("requires-python", ""),
        "dependencies": sorted(project.get("dependencies", [])),
        "optional-dependencies": {k: sorted(v) for k, v in sorted(project.get("optional-dependencies", {}).items())},
    }
    return hashlib.sha256(json.dumps(table, sort_keys=True).encode()).hexdigest()


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def locked_pins(lock: Path = LOCK) -> dict[str, str]:
    """Package name (canonical) -> pinned version."""
    pins: dict[str, str] = {}
    for line in lock.read_text(encoding="utf-8").splitlines():
        match = PIN.match(line)
        if match:
            pins[canonical(match.group(1))] = match.group(2)
    return pins


def lock_digest(lock: Path = LOCK) -> str | None:
    for line in lock.read_text(encoding="utf-8").splitlines():
        if line.startswith(DIGEST_PREFIX):
            return line[len(DIGEST_PREFIX) :].strip()
    return None


def local_pins(lock: Path = LOCK) -> dict[str, str]:
    """The pins with a local version label (``2.13.0+cpu``): PyPI serves none of them, a wheel folder must."""
    return {name: version for name, version in locked_pins(lock).items() if "+" in version}


# where torch's CPU builds come from when a machine does not keep them on disk
TORCH_CPU_INDEX = "https://download.pytorch.org/whl/cpu"


def missing_wheels(folder: Path, lock: Path = LOCK) -> list[str]:
    """``name==version`` of each local pin with no wheel file in ``folder`` (wheel names use ``_`` for ``-``)."""
    have = {path.name.lower() for path in folder.glob("*.whl")} if folder.is_dir() else set()
    missing = []
    for name, version in sorted(local_pins(lock).items()):
        prefix = f"{name.replace('-', '_')}-{version}-".lower()
        if not any(wheel.startswith(prefix) for wheel in have):
            missing.append(f"{name}=={version}")
    return missing


def wheels(folder: Path) -> int:
    missing = missing_wheels(folder)
    if missing:
        print(f"lockfile: {', '.join(missing)} is on no registry pip is given and not in {folder}: put its wheel there "
              f"(PyTorch's CPU index, {TORCH_CPU_INDEX}, serves it), or run make with LOCAL_WHEELS=FOLDER naming the "
              "folder that holds it", file=sys.stderr)
        return 1
    return 0


def refresh(pip_compile: str, packages: list[str]) -> None:
    out = LOCK.with_suffix(".tmp")
    if packages:  # pip-compile keeps the pins it finds in its output file and moves only --upgrade-package ones
        out.write_text(LOCK.read_text(encoding="utf-8"), encoding="utf-8")
        upgrade = [arg for name in packages for arg in ("--upgrade-package", name)]
    else:
        upgrade = ["--upgrade"]
    command = [
        pip_compile, "--quiet", "--all-extras", "--generate-hashes", "--strip-extras", "--allow-unsafe",
        "--no-emit-index-url", "--no-emit-find-links", "--no-emit-trusted-host", *upgrade,
        "--output-file", str(out.relative_to(ROOT)), PYPROJECT.name,  # relative: the lock's header names no folder
    ]  # fmt: skip
    try:
        subprocess.run(command, check=True, cwd=ROOT)
        # pip-compile's header names the file it wrote: name the lock instead
        body = out.read_text(encoding="utf-8").replace(str(out.relative_to(ROOT)), str(LOCK.relative_to(ROOT)))
    finally:
        out.unlink(missing_ok=True)
    header = f"{DIGEST_PREFIX}{pyproject_digest()}\n# refresh: make lock (Python {LOCKED_PYTHON}, x86_64 Linux)\n"
    partial = LOCK.with_suffix(".partial")
    partial.write_text(header + body, encoding="utf-8")
    partial.replace(LOCK)
    print(f"lockfile: {len(locked_pins())} packages pinned in {LOCK.relative_to(ROOT)}")


def check(python: str) -> int:
    """Compare PYTHON's installed distributions with the lock; print every locked version."""
    probe = (
        "import importlib.metadata as m, json; "
        "print(json.dumps({d.metadata['Name']: d.version for d in m.distributions()}))"
    )
    installed = {canonical(k): v for k, v in json.loads(subprocess.check_output([python, "-c", probe])).items()}
    pins = locked_pins()
    wrong = []
    for name, version in sorted(pins.items()):
        have = installed.get(name)
        print(f"  {name}=={version}" + ("" if have == version else f"   <- installed: {have}"))
        if have != version:
            wrong.append(name)
    if lock_digest() != pyproject_digest():
        print("lockfile: requirements/lock.txt is older than pyproject.toml's dependencies: run 'make lock'")
        return 1
    if wrong:
        print(f"lockfile: {len(wrong)} of {len(pins)} packages differ from the lock: {', '.join(wrong)}")
        return 1
    print(f"lockfile: all {len(pins)} locked packages installed at their locked versions")
    return 0


def main(argv: list[str]) -> int:
    if len(argv) < 2 or argv[0] not in {"refresh", "check", "wheels"} or (argv[0] != "refresh" and len(argv) != 2):
        print("\n".join(__doc__.strip().splitlines()[2:9]), file=sys.stderr)
        return 2
    if argv[0] == "refresh":
        try:
            refresh(argv[1], argv[2:])
        except (OSError, subprocess.CalledProcessError) as err:
            print(f"lockfile: refresh failed ({err}); requirements/lock.txt is unchanged", file=sys.stderr)
            return 1
        return 0
    if argv[0] == "wheels":
        return wheels(Path(argv[1]))
    return check(argv[1])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
