"""scripts/system-deps.sh installs every Debian package the tests, the demo and the package run or load.

The map sits at the end of scripts/system-deps.sh (``kind name package group``); the script installs its
``gl``/``ros``/``opt`` package column. These tests

(a) scan tests/ and src/ for the external commands run (ROS 1 command names anywhere in the code, the first
    word of every subprocess / ``shutil.which`` call), the ROS modules imported from Debian and the system
    libraries pyorbslam3 links and glcontext dlopens, and require the map to name each;
(b) require every mapped package to be installed by the script, directly or through the recursive
    ``Depends:`` of what it installs (``apt-cache depends --recurse``), so that ``--no-install-recommends``
    cannot leave one out (rosbash is only a Recommends of ros-core: ``rosrun`` was missing on a new machine);
(c) where a command / library / module is on this machine, require ``dpkg -S`` to name a package of that
    closure as its owner.

A command with no package in the closure fails; only a ``ros`` package this distribution does not have at
all is allowed (that is system-deps.sh's rule too: the ROS tests then skip). Skips where apt-cache is absent.
"""

from __future__ import annotations

import ast
import functools
import glob
import importlib.util
import os
import re
import shutil
import subprocess
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "system-deps.sh"
MAP: Path | None = None  # None: the map inside scripts/system-deps.sh (its --map)
DIST = Path(os.environ.get("ROS_DIST_PACKAGES", "/usr/lib/python3/dist-packages"))

KINDS = {"cmd", "lib", "py", "meta"}
GROUPS = {"gl", "ros", "opt", "dep", "venv"}
# ROS 1 command-line tools: a string literal equal to one of these, anywhere in tests/ or src/, is a command run.
ROS_COMMANDS = frozenset({
    "roscore", "roslaunch", "rosrun", "rosbag", "rostopic", "rosnode", "rosparam", "rosmsg", "rossrv", "rosservice",
    "rospack", "rosmaster", "rosclean", "roswtf", "rosed", "roscd", "rosls", "roscp", "rosversion", "rosdep",
    "catkin_find", "catkin_make", "rqt", "rviz",
})  # fmt: skip
# Calls whose first argument is a command line (or, for which, a command name).
RUNNERS = frozenset({
    "run", "Popen", "call", "check_call", "check_output", "start", "start_process", "which", "execv", "execvp",
    "execvpe", "spawnlp",
})  # fmt: skip
ROS_MODULE = re.compile(r"^(ros[a-z0-9_]*|[a-z0-9_]+_msgs|genpy|genmsg|message_filters|catkin|catkin_pkg|cv_bridge)$")
APT_DEPENDS = [
    "apt-cache", "depends", "--recurse", "--no-recommends", "--no-suggests", "--no-conflicts", "--no-breaks",
    "--no-replaces", "--no-enhances",
]  # fmt: skip

needs_apt = pytest.mark.skipif(
    shutil.which("apt-cache") is None or shutil.which("dpkg") is None,
    reason="not a Debian/Ubuntu machine (no apt-cache/dpkg): scripts/system-deps.sh does not apply",
)


@dataclass(frozen=True)
class Entry:
    kind: str
    name: str
    package: str
    group: str
    line: int

    def __str__(self) -> str:
        return f"{self.kind} {self.name} -> {self.package} ({self.group}, the system-deps.sh map:{self.line})"


def map_text(path: Path | None = MAP) -> str:
    """The map system-deps.sh installs from: its own (``--map``), or the file ``path`` (an edited copy)."""
    if path is not None:
        return path.read_text()
    res = subprocess.run(["bash", str(SCRIPT), "--map"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip(), f"system-deps.sh --map: {res.stderr}"
    return res.stdout


def read_map(path: Path | None = MAP) -> list[Entry]:
    out = []
    for n, raw in enumerate(map_text(path).splitlines(), 1):
        words = raw.split("#", 1)[0].split()
        if words:
            assert len(words) == 4, f"the system-deps.sh map:{n}: want 'kind name package group', got {raw!r}"
            out.append(Entry(*words, line=n))
    return out


def listed_packages(map_path: Path | None = MAP) -> tuple[str, ...]:
    """What system-deps.sh installs (asked from the script itself, so the check follows what it really reads)."""
    env = dict(os.environ)
    env.pop("SYSTEM_DEPS_LIST", None)
    if map_path is not None:
        env["SYSTEM_DEPS_LIST"] = str(map_path)
    res = subprocess.run(
        ["bash", str(SCRIPT), "--list"],
        env=env,
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert res.returncode == 0, f"system-deps.sh --list: {res.stderr}"
    return tuple(line.split()[1] for line in res.stdout.splitlines())


@functools.cache
def closure(packages: tuple[str, ...]) -> frozenset[str]:
    """``packages`` and everything in their recursive Depends/PreDepends (alternatives and providers included,
    as apt-cache lists them). Cached per session: about 1 s for our list."""
    res = subprocess.run([*APT_DEPENDS, *packages], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return frozenset(_bare(line) for line in res.stdout.splitlines() if line and not line[0].isspace())


def known_to_apt(packages: list[str]) -> set[str]:
    """Those of ``packages`` this distribution's apt knows (only asked when something is missing)."""
    res = subprocess.run(["apt-cache", "depends", *packages], capture_output=True, text=True, timeout=120)
    return {_bare(line) for line in res.stdout.splitlines() if line and not line[0].isspace()}


def _bare(name: str) -> str:
    """``<python3:any>`` / ``libgl1:amd64`` -> the package name."""
    return name.strip().strip("<>").split(":", 1)[0]


def _spellings(path: str) -> set[str]:
    """``path``, its target, and their /usr-merged twins (dpkg knows libc6's files as /lib/...)."""
    tries = {path, os.path.realpath(path)}
    return tries | {t.removeprefix("/usr") if t.startswith("/usr/") else "/usr" + t for t in tries}


def dpkg_owners(paths: list[str]) -> dict[str, set[str]]:
    """path -> the packages ``dpkg -S`` names for it (one dpkg call for them all)."""
    tries = sorted({t for p in paths for t in _spellings(p)})
    res = subprocess.run(["dpkg", "-S", *tries], capture_output=True, text=True, timeout=60)
    by_file: dict[str, set[str]] = {}
    for line in res.stdout.splitlines():
        names, sep, file = line.partition(": ")
        if sep and not line.startswith("diversion "):
            by_file.setdefault(file, set()).update(_bare(x) for x in names.split(", "))
    return {p: {o for t in _spellings(p) for o in by_file.get(t, ())} for p in paths}


# ---------------------------------------------------------------- (a) the scan


def _sources() -> list[Path]:
    me = Path(__file__).resolve()
    files = sorted((REPO / "tests").rglob("*.py")) + sorted((REPO / "src").rglob("*.py"))
    return [f for f in files if f.resolve() != me]


@functools.cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), str(path))


def _first_word(node: ast.AST, assigned: dict[str, list[ast.AST]]) -> list[str]:
    """The command name(s) a runner's first argument starts with, where the source says so literally."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value.split()[0]] if node.value.split() else []
    if isinstance(node, (ast.List, ast.Tuple)) and node.elts:
        return _first_word(node.elts[0], {}) if isinstance(node.elts[0], ast.Constant) else []
    if isinstance(node, ast.Name):  # cmd = ["rosbag", ...]; subprocess.run(cmd)
        return [w for value in assigned.get(node.id, []) for w in _first_word(value, {})]
    return []


def _key_constants(tree: ast.AST) -> set[int]:
    """String literals used as mapping keys (``d["rostopic"]``, ``d.get("rostopic")``, ``{"rostopic": ...}``):
    a rig file's field name, not a command."""
    keys: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript):
            keys.add(id(node.slice))
        elif isinstance(node, ast.Dict):
            keys.update(id(k) for k in node.keys if k is not None)
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in ("get", "pop", "setdefault")
            and node.args
        ):
            keys.add(id(node.args[0]))
    return keys


def scan_commands() -> dict[str, list[str]]:
    """command -> where the code runs it."""
    found: dict[str, list[str]] = {}
    for path in _sources():
        tree = _tree(path)
        assigned: dict[str, list[ast.AST]] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Assign):
                for target in node.targets:
                    if isinstance(target, ast.Name):
                        assigned.setdefault(target.id, []).append(node.value)
        keys = _key_constants(tree)
        for node in ast.walk(tree):
            words: list[str] = []
            if isinstance(node, ast.Constant) and node.value in ROS_COMMANDS and id(node) not in keys:
                words = [str(node.value)]
            elif isinstance(node, ast.Call) and node.args:
                func = node.func
                name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
                if name in RUNNERS:
                    words = _first_word(node.args[0], assigned)
            for w in words:
                found.setdefault(w, []).append(f"{path.relative_to(REPO)}:{getattr(node, 'lineno', '?')}")
    return found


def _local_and_pypi_modules() -> set[str]:
    local = {p.stem for p in _sources()} | {p.parent.name for p in _sources() if p.name == "__init__.py"}
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    reqs = list(project.get("dependencies", [])) + [
        r for extra in project.get("optional-dependencies", {}).values() for r in extra
    ]
    pypi = {re.split(r"[\s<>=!~;\[]", r, maxsplit=1)[0].lower().replace("-", "_") for r in reqs}
    return local | pypi


def scan_ros_modules() -> dict[str, list[str]]:
    """Debian ROS modules (top-level names) imported by tests/ and src/ -> where."""
    skip = _local_and_pypi_modules()
    found: dict[str, list[str]] = {}
    for path in _sources():
        for node in ast.walk(_tree(path)):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module.split(".")[0]]
            elif (isinstance(node, ast.Call) and ast.unparse(node.func).endswith("find_spec") and node.args
                  and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
                names = [node.args[0].value.split(".")[0]]  # looked up, not imported: still needed
            for n in names:
                if ROS_MODULE.match(n) and n not in skip:
                    found.setdefault(n, []).append(f"{path.relative_to(REPO)}:{node.lineno}")
    return found


def _extension(module: str, pattern: str) -> Path | None:
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.submodule_search_locations:
        return None
    hits = sorted(glob.glob(os.path.join(next(iter(spec.submodule_search_locations)), pattern)))
    return Path(hits[0]) if hits else None


def scan_libraries() -> dict[str, tuple[str | None, str]]:
    """System libraries the installed pyorbslam3 links (ldd, outside its own wheel) and glcontext dlopens:
    soname -> (resolved path or None when not found, who needs it)."""
    out: dict[str, tuple[str | None, str]] = {}
    core = _extension("pyorbslam3", "_core*.so")
    if core is not None and shutil.which("ldd"):
        wheel = str(core.parent.parent)  # site-packages: pyorbslam3/ and pyorbslam3.libs/ are its own
        res = subprocess.run(["ldd", str(core)], capture_output=True, text=True, timeout=60)
        for line in res.stdout.splitlines():
            m = re.match(r"\s*(\S+) => (not found|\S+)", line)
            if m and not m.group(2).startswith(wheel):
                out[m.group(1)] = (None if m.group(2) == "not found" else m.group(2), "pyorbslam3 (ldd)")
    spec = importlib.util.find_spec("glcontext")
    if spec is not None and spec.origin:
        for name in re.findall(r"find_library\(\s*['\"](\w+)['\"]", Path(spec.origin).read_text()):
            out.setdefault(f"lib{name}.so", (None, "glcontext (dlopen)"))
    return out


def _mapped_lib(soname: str, entries: list[Entry]) -> Entry | None:
    return next((e for e in entries if e.kind == "lib" and (e.name == soname or e.name.startswith(soname + "."))), None)


def test_map_is_well_formed():
    entries = read_map()
    assert entries
    for e in entries:
        assert e.kind in KINDS and e.group in GROUPS, str(e)
        assert (e.name == "-") == (e.kind == "meta"), str(e)
    keys = [(e.kind, e.name) for e in entries if e.kind != "meta"]
    assert len(keys) == len(set(keys)), "an entry is listed twice"


def test_script_installs_the_package_column():
    """system-deps.sh reads the map: its list is exactly the gl/ros packages of the system-deps.sh map."""
    want = {e.package for e in read_map() if e.group in ("gl", "ros", "opt")}
    assert set(listed_packages()) == want


def test_every_command_and_module_the_code_uses_is_mapped():
    entries = read_map()
    commands = scan_commands()
    # the scan must see what we know the suite runs (a scan that finds nothing would pass vacuously)
    assert {"roscore", "roslaunch", "rosrun", "rosbag", "rosmaster"} <= set(commands), sorted(commands)
    mapped = {e.name for e in entries if e.kind == "cmd"}
    missing = {c: where for c, where in commands.items() if c not in mapped}
    assert not missing, f"commands the code runs that the system-deps.sh map does not map: {missing}"
    modules = scan_ros_modules()
    assert {"rospy", "rosbag", "sensor_msgs"} <= set(modules), sorted(modules)
    mapped = {e.name for e in entries if e.kind == "py"}
    missing = {m: where for m, where in modules.items() if m not in mapped}
    assert not missing, f"Debian ROS modules the code imports that the system-deps.sh map does not map: {missing}"


# ---------------------------------------------------------------- (b) the map's packages are installed


def uncovered(entries: list[Entry], packages: tuple[str, ...]) -> list[str]:
    """Entries whose package is not installed by a list ``packages`` (not in its Depends closure)."""
    have = closure(packages)
    return [str(e) for e in entries if e.group != "venv" and e.package not in have]


def _fail_or_skip_absent(problems: list[str], entries: list[Entry]) -> None:
    """Fail on ``problems``; a package the distribution does not have at all is only a skip, unless it is a
    (mandatory) GL one: system-deps.sh's rule too (it warns, the ROS tests skip)."""
    by_text = {str(e): e for e in entries}
    known = known_to_apt(sorted({by_text[p].package for p in problems})) if problems else set()
    absent = [p for p in problems if by_text[p].group != "gl" and by_text[p].package not in known]
    real = [p for p in problems if p not in absent]
    assert not real, "not installed by scripts/system-deps.sh (nor by its Depends):\n  " + "\n  ".join(real)
    if absent:
        pytest.skip("WARNING: this distribution has no ROS 1 package for: " + "; ".join(absent))


@needs_apt
def test_every_mapped_package_comes_with_system_deps():
    entries = read_map()
    _fail_or_skip_absent(uncovered(entries, listed_packages()), entries)


@needs_apt
def test_libraries_pyorbslam3_and_moderngl_load_are_covered():
    entries = read_map()
    have = closure(listed_packages())
    problems = []
    libs = {k: v for k, v in scan_libraries().items() if _mapped_lib(k, entries) is None}
    owned = dpkg_owners([p for p, _ in libs.values() if p])
    for soname, (path, who) in sorted(libs.items()):
        owners = owned[path] if path else set()
        if not owners & have:
            problems.append(f"{soname} ({who}; {path or 'not found'}; dpkg: {sorted(owners) or 'no package'})")
    assert not problems, "libraries neither mapped in the system-deps.sh map nor from its packages:\n  " + "\n  ".join(
        problems
    )


@needs_apt
def test_check_catches_a_missing_package():
    """The regression this check exists for: without rosbash in the list, rosrun is reported."""
    entries = read_map()
    assert any(e.kind == "cmd" and e.name == "rosrun" and e.package == "rosbash" for e in entries), (
        "the system-deps.sh map no longer maps rosrun to rosbash"
    )
    if "rosbash" not in closure(listed_packages()):
        pytest.skip("this distribution has no rosbash")
    without = tuple(p for p in listed_packages() if p != "rosbash")
    problems = uncovered(entries, without)
    assert any(p.startswith("cmd rosrun -> rosbash") for p in problems), problems


# ---------------------------------------------------------------- (c) what is here comes from those packages


def _ldconfig() -> dict[str, list[str]]:
    res = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True, timeout=60)
    out: dict[str, list[str]] = {}
    for line in res.stdout.splitlines():
        m = re.match(r"\s*(\S+) \(.*\) => (\S+)", line)
        if m:
            out.setdefault(m.group(1), []).append(m.group(2))
    return out


def _on_this_machine(e: Entry, libs: dict[str, list[str]]) -> list[str]:
    if e.kind == "cmd":
        if os.path.isabs(e.name):
            return [e.name] if os.path.exists(e.name) else []
        found = shutil.which(e.name)
        return [found] if found else []
    if e.kind == "lib":
        return sorted(glob.glob(e.name)) if "/" in e.name else libs.get(e.name, [])
    if e.kind == "py":
        cands = [DIST / e.name / "__init__.py", DIST / f"{e.name}.py", *DIST.glob(f"{e.name}.cpython-*.so")]
        return [str(p) for p in cands if p.exists()][:1]
    return []


@needs_apt
def test_what_is_installed_here_comes_from_system_deps_packages():
    entries = read_map()
    have = closure(listed_packages())
    libs = _ldconfig()
    here = [(e, path) for e in entries if e.group != "venv" for path in _on_this_machine(e, libs)]
    owned = dpkg_owners([path for _, path in here])
    problems = [
        f"{e}: {path} belongs to {sorted(owned[path]) or 'no Debian package'}"
        for e, path in here
        if not owned[path] & have
    ]
    checked = len(here)
    assert not problems, "installed here, but not from a system-deps package:\n  " + "\n  ".join(problems)
    print(f"\n{checked} installed commands/libraries/modules checked against dpkg")
