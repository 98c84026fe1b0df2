"""The workspace is colcon-installable and flies from the install tree alone (issue 14, item 2; issue 21).

Only ``ros2_ws/src`` is copied into a temporary workspace, as a ROS user copies packages into their own
colcon workspace (no repository ``config/``, ``scripts/`` or README beside it), and ``colcon build``
(colcon pinned in requirements-test.txt) builds every package there into a temporary build/install
base; the source tree gets nothing (checked with git). Everything then runs in an
*isolated interpreter* that cannot see the source tree: a fresh venv (stdlib only) whose one ``.pth``
line adds a directory of symlinks to the project venv's third-party site-packages **minus** every
``ea_*`` entry and every ``.pth`` file, so the editable installs (``__editable__*`` finders, ``ea_*``
dist-info) do not exist for it. The colcon install comes in the way a user brings it in, by sourcing
``install/setup.bash`` (PYTHONPATH, AMENT_PREFIX_PATH); the project venv stays the ROS underlay
(message packages, rmw). A ``sitecustomize`` in the isolated venv writes, at exit of every process
(the flight driver, the kernel warm-up, each node started by ``run_graph`` as ``python -m``), the file
of every ``ea_*`` module it imported; the test asserts all of them lie under the install base.

Flight: ``fly(flight_config("paper_text"), 1.0, "graph", default_out_dir(...))`` with the working
directory in tmp: the presets must come from ``install/ea_bringup/share/ea_bringup/config`` (ament
index) and nowhere else, the run from ``./runs``, and the bag (read with rosbags, an independent
reader) must hold a full second of lockstep flight. ROS_DOMAIN_ID 140, LOCALHOST discovery.

A second test imports every module of each package with only that package and its *declared*
(package.xml) workspace dependencies on the path, from the same build (colcon's default isolated
layout keeps one site-packages per package). A third checks statically (ast) that each package.xml
declares the package's imports under rosdep keys.

The kernels run uncompiled here (``NUMBA_DISABLE_JIT=1``): numba keys its cache by source path, so the
project's warm cache does not apply to the install's copies and compiling them took 90 s of the test's
120 s; the 1 s flight in plain Python takes a few seconds. Compiled-kernel flights are every other test's job.
"""

from __future__ import annotations

import ast
import graphlib
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import time
import venv
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[4]
SRC = REPO / "ros2_ws" / "src"
PROJECT_SITE = Path(sysconfig.get_paths()["purelib"])  # the project venv's site-packages (this interpreter's)
DOMAIN_ID = 140
FLIGHT_S = 1.0
#: One message per lockstep step on each of these (as in test_bringup_graph).
PER_STEP = ("/clock", "/sim/ground_truth", "/sim/applied_wrench", "/odom", "/reference", "/cmd",
            "/controller/diagnostics", "/imu")
NODE_MODULES = {"ea_sim.sim_node", "ea_estimator.estimator_node", "ea_reference.reference_node",
                "ea_controller.controller_node", "ea_bringup.recorder_node"}

#: Workspace imports that package.xml cannot declare: each closes a dependency cycle, which colcon refuses.
#: (importer, imported) -> why; remove an entry (and declare the dependency) once the cycle is broken.
KNOWN_UNDECLARED: dict[tuple[str, str], str] = {}

#: Third-party import name -> the rosdep key its package.xml declares (ROS packages are their own keys).
ROSDEP_KEYS = {
    "numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml", "matplotlib": "python3-matplotlib",
    "numba": "python3-numba", "zstandard": "python3-zstandard", "lz4": "python3-lz4", "mcap": "python3-mcap-pip",
    "mcap_ros2": "mcap-ros2-support", "control": "python-control-pip", "dask": "python3-dask",
    "foxglove": "python3-foxglove-sdk-pip", "pytest": "python3-pytest", "hypothesis": "python3-hypothesis",
    "rosbags": "python3-rosbags-pip", "websockets": "python3-websockets", "coverage": "python3-coverage",
    "filterpy": "python3-filterpy-pip",
}
#: Keys declared although rosdep (rosdistro, 2026-08) has no entry yet -> the pip requirement that provides them.
KEYS_WITHOUT_ROSDEP_ENTRY = {
    "python3-zstandard": "zstandard", "python3-lz4": "lz4", "python3-mcap-pip": "mcap", "python3-dask": "dask",
    "python3-distributed": "distributed", "python3-foxglove-sdk-pip": "foxglove-sdk",
    "python3-filterpy-pip": "filterpy",
}
#: Imports that need one more key than their own (dask.distributed lives in the `distributed` distribution).
EXTRA_KEYS = {("dask", "distributed"): "python3-distributed"}
ROS_PACKAGES = {"rclpy", "ament_index_python", "rcl_interfaces", "builtin_interfaces", "std_msgs", "geometry_msgs",
                "nav_msgs", "sensor_msgs", "rosgraph_msgs", "trajectory_msgs", "diagnostic_msgs"}

SITECUSTOMIZE = '''\
"""Written by test_bringup_colcon_install: at exit, the file of every ea_* module this process imported
(the module run with ``python -m`` is ``__main__``: recorded under its own name)."""
import atexit
import json
import os
import sys


def _record_workspace_modules():
    log_dir = os.environ.get("EA_TEST_IMPORT_LOG")
    if not log_dir:
        return
    modules = {name: getattr(module, "__file__", None) for name, module in list(sys.modules.items())
               if name.partition(".")[0].startswith("ea_")}
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if spec is not None and spec.name.partition(".")[0].startswith("ea_"):
        modules[spec.name] = getattr(main, "__file__", None)
    with open(os.path.join(log_dir, f"{os.getpid()}.json"), "w") as out:
        json.dump({"argv": sys.orig_argv, "executable": sys.executable, "modules": modules}, out)


atexit.register(_record_workspace_modules)
'''

DRIVER = '''\
"""Flies 1 s of the graph from the install tree (run by the isolated interpreter, cwd = a fresh directory)."""
import importlib.metadata
import json
import sys
import time
from pathlib import Path

from ea_bringup.flight import fly
from ea_flight.flight_config import flight_config, known_presets, preset_directories, preset_path
from ea_bringup.graph import default_out_dir

report = {"executable": sys.executable, "sys_path": sys.path,
          "preset_directories": [str(d) for d in preset_directories()], "known_presets": known_presets(),
          "preset_path": str(preset_path("paper_text")), "distributions": {}, "entry_points": {}}
for dist in importlib.metadata.distributions():
    name = dist.metadata["Name"]
    if name.startswith("ea_"):
        report["distributions"][name] = str(dist.locate_file(""))
        for ep in dist.entry_points:
            if ep.group == "console_scripts":
                function = ep.load()
                report["entry_points"][ep.name] = [ep.value, sys.modules[function.__module__].__file__]
out_dir = default_out_dir("colcon_install")
start = time.monotonic()
result = fly(flight_config("paper_text"), float(sys.argv[2]), "graph", out_dir, domain_id=int(sys.argv[3]))
report.update(out_dir=str(out_dir), bag=str(result.recording), steps=result.config.steps(),
              fly_wall_s=time.monotonic() - start)
Path(sys.argv[1]).write_text(json.dumps(report, indent=1))
'''


@dataclass(frozen=True)
class Install:
    """A colcon build of the workspace and an interpreter that sees it but not the editable installs."""

    base: Path  # the temporary directory holding build/, install/, log/, the isolated venv
    install: Path
    python: Path  # the isolated interpreter
    build_s: float

    def site(self, package: str) -> Path:
        """The site-packages of one package in the (isolated-layout) install."""
        (found,) = (self.install / package / "lib").glob("python3*/site-packages")
        return found


# ----------------------------------------------------------------------------------------------- helpers


def _package_dirs() -> list[Path]:
    return sorted(p.parent for p in SRC.glob("*/package.xml"))


def _declared(package_dir: Path) -> dict[str, set[str]]:
    """{"exec": keys, "test": keys} of a package.xml (format 3: ``depend`` counts as both)."""
    root = ET.parse(package_dir / "package.xml").getroot()
    both = {e.text.strip() for e in root.iter("depend") if e.text}
    return {"exec": both | {e.text.strip() for e in root.iter("exec_depend") if e.text},
            "test": both | {e.text.strip() for e in root.iter("test_depend") if e.text}}


def _imports(files: list[Path]) -> dict[str, set[str]]:
    """Absolute imports of ``files`` (lazy ones inside functions too): top-level name -> full dotted names."""
    found: dict[str, set[str]] = {}
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.partition(".")[0], set()).add(name)
    return found


def _workspace_closure(package: str, deps: Mapping[str, set[str]]) -> set[str]:
    """``package`` and every workspace package it depends on, recursively."""
    seen, todo = {package}, [package]
    while todo:
        for dep in deps[todo.pop()]:
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    return seen


def _workspace_deps(extra: bool) -> dict[str, set[str]]:
    """Declared workspace exec dependencies of each package (plus the KNOWN_UNDECLARED ones if ``extra``)."""
    packages = {p.name for p in _package_dirs()}
    deps = {p.name: _declared(p)["exec"] & packages for p in _package_dirs()}
    if extra:
        for importer, imported in KNOWN_UNDECLARED:
            deps[importer].add(imported)
    return deps


def _ld_library_path() -> str:
    """What the ros_wheels_bootstrapper .pth (skipped by the isolated interpreter) would put on LD_LIBRARY_PATH."""
    prefix = PROJECT_SITE.parents[2]
    parts = [str(prefix / "lib"), *sorted(str(p) for p in PROJECT_SITE.glob("ros_*.libs") if p.is_dir())]
    return os.pathsep.join(parts + [p for p in os.environ.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p])


def _base_environment(base: Path) -> dict[str, str]:
    """A clean environment: no PYTHONPATH, no venv, the ROS underlay (project venv), this test's domain."""
    env = {k: v for k, v in os.environ.items() if k in ("HOME", "LANG", "LC_ALL", "TERM", "TMPDIR", "USER")}
    env.update(
        PATH=os.pathsep.join(p for p in os.environ.get("PATH", "").split(os.pathsep)
                             if p and Path(p).resolve() != Path(sys.executable).parent.resolve()) or "/usr/bin:/bin",
        AMENT_PREFIX_PATH=str(PROJECT_SITE.parents[2]),  # the ROS underlay: message packages, rmw (pip wheels)
        LD_LIBRARY_PATH=_ld_library_path(),
        _ROS_WHEELS_BOOTSTRAP_COMPLETE="1",
        RMW_IMPLEMENTATION=os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
        ROS_DOMAIN_ID=str(DOMAIN_ID),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        EA_NUMBA_CACHE_DIR=str(base / "numba_cache"),
        # numba keys its cache by the source file's path, so the install's copies would be compiled again
        # (~90 s of this test's 120 s): here the kernels run as the plain Python they are written in, which is
        # what this test is about (where modules come from), not speed. Everything else still imports numba.
        NUMBA_DISABLE_JIT="1",
        PYTHONDONTWRITEBYTECODE="1",
    )
    return env


def _git_ignored(paths: tuple[str, ...]) -> set[str]:
    """Ignored entries (build artefacts: egg-info, build/, install/, log/, __pycache__) under ``paths``."""
    done = subprocess.run(["git", "--no-optional-locks", "status", "--porcelain", "--ignored", "--", *paths],
                          cwd=REPO, capture_output=True, text=True, check=True)
    return {line for line in done.stdout.splitlines() if line.startswith("!!")}


def _make_isolated_python(base: Path) -> Path:
    """A stdlib-only venv that sees the project venv's third-party packages but no ea_* entry and no .pth hook."""
    env_dir = base / "isolated_python"
    venv.EnvBuilder(with_pip=False, symlinks=True).create(env_dir)
    (site,) = (env_dir / "lib").glob("python3*/site-packages")
    farm = base / "third_party_site"
    farm.mkdir()
    for entry in PROJECT_SITE.iterdir():
        if entry.name.startswith(("ea_", "__editable__")) or entry.suffix == ".pth" or entry.name == "__pycache__":
            continue
        (farm / entry.name).symlink_to(entry)
    (site / "ea_test_third_party.pth").write_text(f"{farm}\n")
    (site / "sitecustomize.py").write_text(SITECUSTOMIZE)
    return env_dir / "bin" / "python"


def _import_logs(log_dir: Path) -> list[dict[str, object]]:
    return [json.loads(p.read_text()) for p in sorted(log_dir.glob("*.json"))]


def _under(path: str | None, root: Path) -> bool:
    return path is not None and Path(path).resolve().is_relative_to(root.resolve())


def _role(argv: list[str]) -> str:
    """A readable name of a recorded process: the module run with -m, else the script."""
    if "-m" in argv:
        return argv[argv.index("-m") + 1]
    if "-c" in argv:
        return "-c"
    return Path(argv[1]).name if len(argv) > 1 else argv[0]


# ----------------------------------------------------------------------------------------------- fixture


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Install]:
    """``colcon build`` of the workspace into a temporary base (once for this module)."""
    colcon = Path(sys.executable).parent / "colcon"
    if not colcon.is_file():
        colcon_on_path = shutil.which("colcon")
        assert colcon_on_path, "colcon is not installed: pip install -r requirements-test.txt (scripts/bootstrap.sh)"
        colcon = Path(colcon_on_path)
    base = tmp_path_factory.mktemp("colcon")
    watched = ("ros2_ws", "config")
    before = _git_ignored(watched) if (REPO / ".git").exists() else None
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "COLCON_DEFAULTS_FILE")}
    env["COLCON_HOME"] = str(base / "colcon_home")  # no user defaults or mixins
    # What ROS users do: copy the packages (only ros2_ws/src) into a workspace of their own and build there;
    # nothing outside the packages (the repository's config/, scripts/, README) comes along.
    workspace_src = base / "ws" / "src"
    skipped = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "install", "log", ".pytest_cache")
    shutil.copytree(SRC, workspace_src, symlinks=False, ignore=skipped)
    cmd = [str(colcon), "--log-base", str(base / "log"), "build", "--base-paths", str(workspace_src),
           "--build-base", str(base / "build"), "--install-base", str(base / "install"),
           "--event-handlers", "desktop_notification-", "status-", "terminal_title-"]
    start = time.monotonic()
    done = subprocess.run(cmd, cwd=base, env=env, capture_output=True, text=True, timeout=600, check=False)
    build_s = time.monotonic() - start
    assert done.returncode == 0, f"{' '.join(cmd)} failed:\n{done.stdout[-4000:]}\n{done.stderr[-4000:]}"
    print(f"\ncolcon build: {build_s:.1f} s ({' '.join(cmd)})")
    if before is not None:
        new = _git_ignored(watched) - before
        assert not new, f"colcon build wrote into the source tree: {sorted(new)}"
    yield Install(base, base / "install", _make_isolated_python(base), build_s)


# ----------------------------------------------------------------------------------------------- tests


def test_flight_from_the_install_tree_alone(colcon_install: Install, tmp_path: Path) -> None:
    """1 s of the node graph from the install: presets from its share/, run under ./runs, every ea_* module from it."""
    from rosbags.rosbag2 import Reader

    inst = colcon_install
    share_config = inst.install / "ea_bringup" / "share" / "ea_bringup" / "config"
    presets = sorted(p.name for p in (REPO / "config").glob("*.yaml"))
    assert sorted(p.name for p in share_config.glob("*.yaml")) == presets
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    log_dir = tmp_path / "imports"
    log_dir.mkdir()
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    report_file = tmp_path / "report.json"
    env = _base_environment(inst.base)
    env["EA_TEST_IMPORT_LOG"] = str(log_dir)
    script = 'source "$1/setup.bash" && shift && exec "$@"'  # what a user does: source the install, run
    cmd = ["bash", "-c", script, "bash", str(inst.install), str(inst.python), str(driver), str(report_file),
           str(FLIGHT_S), str(DOMAIN_ID)]
    start = time.monotonic()
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900, check=False)
    wall = time.monotonic() - start
    assert done.returncode == 0, f"flight from the install failed:\n{done.stdout[-3000:]}\n{done.stderr[-6000:]}"
    report = json.loads(report_file.read_text())

    # the interpreter and its path: the isolated venv, the install's site-packages first, no source tree
    assert Path(report["executable"]).parent == inst.python.parent
    assert not [p for p in report["sys_path"] if p and _under(p, SRC)], report["sys_path"]
    assert {n: _under(p, inst.install) for n, p in report["distributions"].items()} == \
        {p.name: True for p in _package_dirs()}
    # presets: only the installed share/ea_bringup/config, found through the ament index
    assert report["preset_directories"] == [str(share_config)]
    assert Path(report["preset_path"]) == share_config / "paper_text.yaml"
    assert set(report["known_presets"]) == {p.stem for p in (REPO / "config").glob("*.yaml")}
    # every node is a console script in lib/<package>/<module name> whose entry point is the module's main
    nodes = {f"{p.parent.parent.name}.{p.stem}" for p in SRC.glob("*/ea_*/*_node.py")}
    assert {f"{v.partition(':')[0]}" for v, _ in report["entry_points"].values()} == nodes
    for name, (value, module_file) in report["entry_points"].items():
        package = value.partition(".")[0]
        assert value == f"{package}.{name}:main" and _under(module_file, inst.install), (name, value, module_file)
        assert (inst.install / package / "lib" / package / name).is_file(), name
    # the run went to ./runs of the working directory, and the bag holds the whole second
    out_dir = Path(report["out_dir"])
    assert out_dir.parent == cwd / "runs" and Path(report["bag"]) == out_dir / "bag"
    with Reader(Path(report["bag"])) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    steps = report["steps"]
    assert steps == round(FLIGHT_S / 0.001)
    for topic in PER_STEP:
        assert counts.get(topic) == steps, (topic, counts.get(topic), steps)
    assert counts["/sim/step"] == 1  # the sim's done manifest: the flight ran to its end

    # every ea_* module of every process (driver, kernel warm-up, the five nodes) came from the install
    logs = _import_logs(log_dir)
    roles = {_role(log["argv"]): log for log in logs}  # type: ignore[arg-type]
    assert NODE_MODULES | {"ea_bringup.warmup", "driver.py"} <= set(roles), sorted(roles)
    outside = {(_role(log["argv"]), name, path) for log in logs  # type: ignore[arg-type]
               for name, path in log["modules"].items() if not _under(path, inst.install)}  # type: ignore[attr-defined]
    assert not outside, f"ea_* modules imported from outside {inst.install}: {sorted(outside)}"
    deps = _workspace_deps(extra=True)
    for module in NODE_MODULES:
        assert module in roles[module]["modules"], module  # type: ignore[operator]
        # at run time too, a node imports only its package's declared (package.xml) workspace closure
        package = module.partition(".")[0]
        used = {name.partition(".")[0] for name in roles[module]["modules"]}  # type: ignore[attr-defined]
        declared = _workspace_closure(package, deps)
        assert used <= declared, (module, sorted(used - declared))

    from ea_model.jit import kernel_source_hash  # of the source tree (this interpreter's editable install)

    warm = next(inst.base.glob("numba_cache/*/.warm"), None)
    install_hash = warm.parent.name if warm else "n/a"
    print(f"install: {inst.install} (isolated interpreter {inst.python})")
    print(f"presets from: {report['preset_directories']}")
    for role, log in sorted(roles.items()):
        modules: dict[str, str] = log["modules"]  # type: ignore[assignment]
        packages = sorted({n.partition('.')[0] for n in modules})
        print(f"  {role}: {len(modules)} ea_* modules, all under install/ ({', '.join(packages)})")
    print(f"bag {report['bag']}: " + ", ".join(f"{t} {counts[t]}" for t in sorted(counts)))
    print(f"kernel cache key: install {install_hash}, source tree {kernel_source_hash()}")
    print(f"timings: colcon build {inst.build_s:.1f} s; kernel compile (warm-up) "
          f"{warm.read_text().strip() if warm else 'n/a'}; fly() {report['fly_wall_s']:.1f} s; "
          f"whole flight subprocess {wall:.1f} s")


def test_each_package_imports_with_only_its_declared_dependencies(colcon_install: Install, tmp_path: Path) -> None:
    """Every module of a package imports with only its own and its declared dependencies' site-packages on the path."""
    inst = colcon_install
    deps = _workspace_deps(extra=True)
    env = _base_environment(inst.base)
    cwd = tmp_path / "cwd"  # empty: `python -c` puts the working directory on sys.path
    cwd.mkdir()
    failures = []
    for package in sorted(deps):
        closure = _workspace_closure(package, deps)
        site = inst.site(package)
        modules = sorted(".".join(p.relative_to(site).with_suffix("").parts).removesuffix(".__init__")
                         for p in (site / package).rglob("*.py"))
        log_dir = tmp_path / "imports" / package
        log_dir.mkdir(parents=True)
        run_env = dict(env, EA_TEST_IMPORT_LOG=str(log_dir),
                       PYTHONPATH=os.pathsep.join(str(inst.site(p)) for p in sorted(closure)),
                       AMENT_PREFIX_PATH=os.pathsep.join([*(str(inst.install / p) for p in sorted(closure)),
                                                          env["AMENT_PREFIX_PATH"]]))
        code = "import importlib, sys\nfor name in sys.argv[1:]:\n    importlib.import_module(name)\n"
        done = subprocess.run([str(inst.python), "-c", code, *modules], cwd=cwd, env=run_env,
                              capture_output=True, text=True, timeout=300, check=False)
        if done.returncode != 0:
            failures.append(f"{package} (path: {sorted(closure)}):\n{textwrap.indent(done.stderr[-2000:], '  ')}")
            continue
        (log,) = _import_logs(log_dir)
        modules_seen: dict[str, str] = log["modules"]  # type: ignore[assignment]
        stray = {n: p for n, p in modules_seen.items() if not any(_under(p, inst.site(q)) for q in closure)}
        assert not stray, f"{package}: modules from outside its declared dependencies: {stray}"
        others = ", ".join(sorted(closure - {package})) or "nothing else"
        print(f"{package}: {len(modules)} modules import with {others}")
    assert not failures, "\n".join(failures)


def test_package_xml_declares_every_import() -> None:
    """ast: each package's imports (module code: exec_depend; tests: exec or test_depend) under their rosdep keys."""
    packages = {p.name for p in _package_dirs()}
    stdlib = set(sys.stdlib_module_names) | {"_typeshed"}  # _typeshed: type checkers' stdlib stubs (TYPE_CHECKING)
    requirements = "".join((REPO / name).read_text().lower() for name in ("requirements.txt",
                                                                         "requirements-test.txt"))
    problems: list[str] = []
    imported_workspace: set[tuple[str, str]] = set()
    for package_dir in _package_dirs():
        package = package_dir.name
        declared = _declared(package_dir)
        xml_text = (package_dir / "package.xml").read_text()
        test_dir = package_dir / "test"
        helpers = {p.stem for p in test_dir.glob("*.py")} if test_dir.is_dir() else set()
        test_files = sorted(test_dir.rglob("*.py")) if test_dir.is_dir() else []
        for kind, files, allowed in (("module", sorted((package_dir / package).rglob("*.py")), declared["exec"]),
                                     ("test", test_files, declared["exec"] | declared["test"])):
            for top, names in sorted(_imports(files).items()):
                if top in stdlib or top == package or top in helpers:
                    continue
                if top in packages:
                    if kind == "module":
                        imported_workspace.add((package, top))
                        if top not in allowed and (package, top) not in KNOWN_UNDECLARED:
                            problems.append(f"{package}: imports {top} but package.xml has no <exec_depend>{top}")
                    continue  # workspace packages used by tests only: see the package.xml notes (colcon cycles)
                key = top if top in ROS_PACKAGES else ROSDEP_KEYS.get(top)
                if key is None:
                    problems.append(f"{package} ({kind}): import {top}: unknown library, add its key to ROSDEP_KEYS")
                    continue
                keys = {key} | {k for (lib, sub), k in EXTRA_KEYS.items() if lib == top and f"{lib}.{sub}" in names}
                for needed in sorted(keys - allowed):
                    tag = "exec_depend" if kind == "module" else "test_depend (or exec_depend)"
                    problems.append(f"{package} ({kind}): imports {top} but package.xml has no <{tag}>{needed}")
        for key in sorted((declared["exec"] | declared["test"]) & set(KEYS_WITHOUT_ROSDEP_ENTRY)):
            pip_name = KEYS_WITHOUT_ROSDEP_ENTRY[key]
            if f"{pip_name}==" not in requirements:
                problems.append(f"{package}: {key} (no rosdep entry) needs {pip_name} pinned (requirements*.txt)")
            if f"no rosdep key yet; pip: {pip_name}" not in xml_text:
                problems.append(f"{package}: {key} needs the comment 'no rosdep key yet; pip: {pip_name} ...'")
    for edge, why in KNOWN_UNDECLARED.items():
        if edge not in imported_workspace:
            problems.append(f"KNOWN_UNDECLARED {edge} is stale (no longer imported): remove it ({why})")
        elif edge[1] in _declared(SRC / edge[0])["exec"]:
            problems.append(f"{edge[0]} declares {edge[1]}, which closes a dependency cycle colcon refuses ({why})")
    try:  # colcon orders packages topologically over all declared dependencies (exec, build and test)
        graph = {p.name: (_declared(p)["exec"] | _declared(p)["test"]) & packages for p in _package_dirs()}
        order = list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as err:
        problems.append(f"declared workspace dependencies form a cycle (colcon refuses it): {err.args[1]}")
        order = []
    assert not problems, "\n".join(problems)
    print("colcon order:", " ".join(order))
