"""Packaging (issue 21): extras, a core that works without them, and the checkpoint resolver.

None of these tests needs torch, casadi, osqp or filterpy: a missing extra is simulated.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest

from jppd_core import checkpoints as ck
from jppd_core import registry as registry_module
from jppd_core.errors import RegistryError, UserError
from jppd_core.hookspecs import ComponentInfo, hookimpl
from jppd_core.registry import Registry, missing_extra
from jppd_core.testing import make_context

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
HEAVY = {"torch", "casadi", "osqp", "filterpy", "cvxpy", "ray"}
ABSENT = "jppd_test_absent_heavy_module"  # a module no environment has


class FakeDist:
    """The slice of ``importlib.metadata.Distribution`` the registry reads."""

    def __init__(self, requires: list[str], name: str = "jppd-fake") -> None:
        self.requires = requires
        self.metadata = {"Name": name}
        self.version = "0.0"


class FakeEntryPoint:
    def __init__(self, name: str, load: Any, dist: FakeDist | None) -> None:
        self.name, self.value, self.dist, self._load = name, f"{name}_module.plugin", dist, load

    def load(self) -> Any:
        return self._load()


def _missing() -> None:
    raise ModuleNotFoundError(f"No module named {ABSENT!r}", name=ABSENT)


DIST = FakeDist(["numpy>=1.26", f'{ABSENT}>=1; extra == "heavy"', f'{ABSENT}>=1; extra == "all"',
                 'jppd-fake[heavy]; extra == "all"'])


# ------------------------------------------------------------------------------- pyproject
def test_the_core_depends_on_no_heavy_library_and_each_plugin_extra_exists() -> None:
    project = PYPROJECT["project"]
    names = {dep.split(">")[0].split("=")[0].split("<")[0].split("[")[0].strip().lower()
             for dep in project["dependencies"]}
    assert not names & HEAVY, f"core dependencies {sorted(names & HEAVY)} belong in an extra"
    extras = project["optional-dependencies"]
    wanted = {"joint": "torch", "mpc": "casadi", "cbf": "osqp", "kalman": "filterpy", "ethucy": "torch", "ray": "ray"}
    for extra, module in wanted.items():
        assert any(req.startswith(module) for req in extras[extra]), (extra, extras.get(extra))
    (everything,) = extras["all"]
    listed = set(everything.removeprefix("jppd[").removesuffix("]").split(","))
    assert everything.startswith("jppd[") and set(wanted) <= listed <= set(extras) - {"all", "test"}


def test_checkpoints_are_not_package_data() -> None:
    data = PYPROJECT["tool"]["setuptools"]["package-data"]
    assert not [p for pats in data.values() for p in pats if "checkpoints" in p]


def test_setup_script_and_ci_install_every_extra() -> None:
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    assert "all,test" in setup and "torch==" in setup
    ci = (ROOT / ".ci" / "run").read_text()
    assert "setup.sh test" in ci and "JPPD_TEST_ALL=1" in ci


def test_the_first_profile_installs_declared_extras_for_the_first_commands_components() -> None:
    import re

    setup = (ROOT / "scripts" / "setup.sh").read_text()
    first = re.search(r'"\$first" = 1 \]; then extras="([^"]+)"', setup).group(1).split(",")
    declared = PYPROJECT["project"]["optional-dependencies"]
    assert [e for e in first if e not in declared] == []
    # the README's first command: jppd (torch), cbf_qp (osqp), kalman (filterpy), --mcap (mcap)
    assert {"joint", "cbf", "kalman", "mcap"} <= set(first)


# ------------------------------------------------------------------------ missing extras
def test_missing_extra_names_the_plugins_extra() -> None:
    err = ModuleNotFoundError("No module named 'x'", name=f"{ABSENT}.sub")
    line = missing_extra(err, DIST, prefer="plugin")
    assert line == (f"needs the [heavy] extra, which is not installed (No module named {ABSENT!r}): "
                    f"pip install 'jppd-fake[heavy]'")
    assert missing_extra(err, FakeDist(['jppd-fake[heavy]; extra == "all"', f'{ABSENT}; extra == "x"',
                                        f'{ABSENT}; extra == "y"']), prefer="y").endswith("[y]'")
    # not a declared extra: a bug, reported as the import error it is
    assert missing_extra(ModuleNotFoundError("no", name="jppd_nope"), DIST) is None
    assert missing_extra(err, None) is None
    # the module is installed and broke inside: not a missing extra
    assert missing_extra(ModuleNotFoundError("no", name="numpy.nope"), FakeDist(['numpy; extra == "a"'])) is None
    assert missing_extra(ValueError("x"), DIST) is None


def test_a_component_whose_dependency_is_missing_fails_to_build_with_one_line() -> None:
    @hookimpl
    def jppd_register_planners() -> list[ComponentInfo]:
        return [ComponentInfo("heavy_planner", "planner", lambda p, c: _missing(), "needs a heavy module")]

    class Plugin:
        pass

    Plugin.jppd_register_planners = staticmethod(jppd_register_planners)
    reg = Registry.load(entry_points=False)
    reg._dists["heavy"] = DIST
    reg.register_plugin(Plugin, "heavy")
    assert "heavy_planner" in reg.names("planner")  # registered: nothing heavy imported yet
    with pytest.raises(RegistryError) as err:
        reg.create("planner", "heavy_planner", make_context())
    assert err.value.lines == [f"stack.planner: planner 'heavy_planner' (plugin 'heavy') needs the [heavy] extra, "
                               f"which is not installed (No module named {ABSENT!r}): pip install 'jppd-fake[heavy]'"]
    reg._dists["heavy"] = None  # no distribution known: the plain message
    with pytest.raises(RegistryError, match="raised ModuleNotFoundError"):
        reg.create("planner", "heavy_planner", make_context())


def test_a_plugin_that_cannot_import_its_extra_is_skipped_quietly_and_named_when_asked_for(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    real = [ep for ep in registry_module._discover_entry_points() if registry_module._is_builtin(ep)]
    fakes = [FakeEntryPoint("heavy", _missing, DIST), FakeEntryPoint("broken", _missing, FakeDist([]))]
    monkeypatch.setattr(registry_module, "_discover_entry_points", lambda: real + fakes)
    monkeypatch.delenv(registry_module.ENV_ALLOW, raising=False)
    monkeypatch.delenv(registry_module.ENV_BLOCK, raising=False)
    with caplog.at_level(logging.INFO, logger="jppd.registry"):
        reg = Registry.load()
    assert "orca" in reg.names("planner")  # the rest of the registry is there
    assert reg.skipped["heavy"].startswith("needs the [heavy] extra") and "heavy" not in reg.failed
    assert "broken" in reg.failed  # an undeclared module: a broken plugin, warned about
    warned = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert any("'broken'" in w for w in warned) and not any("'heavy'" in w for w in warned)
    with pytest.raises(RegistryError) as err:
        reg.info("planner", "heavy_planner")
    assert "Plugin 'heavy' was not loaded: it needs the [heavy] extra" in str(err.value)


BLOCK_AND_RUN = r"""
import sys
for name in sys.argv[1].split(","):
    sys.modules[name] = None  # as if not installed: import raises ModuleNotFoundError, find_spec gives None
from jppd_core.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.parametrize(
    ("block", "args", "line"),
    [
        ("torch", ["--planner", "jppd"], "stack.planner: planner 'jppd' (plugin 'joint') needs the [joint] extra"),
        ("casadi", ["--planner", "mpc_cv"], "stack.planner: planner 'mpc_cv' (plugin 'mpc') needs the [mpc] extra"),
        ("osqp", ["--set", "stack.safety_filter.type=cbf_qp"],
         "stack.safety_filter: safety_filter 'cbf_qp' (plugin 'cbf') needs the [cbf] extra"),
    ],
)
def test_jppd_run_without_an_extra_exits_2_with_one_line(block: str, args: list[str], line: str) -> None:
    scenario = ROOT / "scenarios" / "plaza_crossing.yaml"
    proc = subprocess.run([sys.executable, "-c", BLOCK_AND_RUN, block, "run", str(scenario), "--episodes", "1",
                           "--set", "episode.time_limit=0.5", *args],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    errs = [ln for ln in proc.stderr.splitlines() if "needs the" in ln]
    assert len(errs) == 1 and errs[0].startswith(line) and errs[0].endswith(f"pip install 'jppd[{line.split('[')[1].split(']')[0]}]'")


def test_jppd_train_without_torch_exits_2_with_one_line() -> None:
    proc = subprocess.run([sys.executable, "-c", BLOCK_AND_RUN, "torch", "train",
                           str(ROOT / "configs" / "train_jppd.yaml"), "--data", str(ROOT / "no_such_dir")],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "jppd train: needs the [joint] extra" in proc.stderr, proc.stderr


# ---------------------------------------------------------------------------- checkpoints
def _tree(root: Path, package: str, name: str, data: bytes = b"x") -> Path:
    d = root / package / "checkpoints"
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_bytes(data)
    return d / name


def test_checkpoints_resolve_from_the_clone_then_from_jppd_checkpoint_dir(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    clone = tmp_path / "clone" / "plugins"
    shipped = _tree(clone, "pkg", "model.pt")
    monkeypatch.delenv(ck.ENV_CHECKPOINT_DIR, raising=False)
    assert ck.find_checkpoint("model.pt", "pkg", clone / "pkg") == shipped
    assert ck.checkpoint_dir("pkg", clone / "pkg") == shipped.parent
    own = tmp_path / "own.pt"
    own.write_bytes(b"y")
    assert ck.find_checkpoint(own, "pkg", clone / "pkg") == own  # a path is taken as it is
    # an installed wheel: the package folder has no checkpoints; JPPD_CHECKPOINT_DIR names roots
    wheel = tmp_path / "site-packages" / "pkg"
    wheel.mkdir(parents=True)
    first, second = tmp_path / "a", tmp_path / "b"
    found = _tree(second, "pkg", "model.pt")
    monkeypatch.setenv(ck.ENV_CHECKPOINT_DIR, f"{first}{os.pathsep}{second}")
    assert ck.checkpoint_dirs("pkg", wheel) == [first / "pkg" / "checkpoints", second / "pkg" / "checkpoints",
                                                wheel / "checkpoints"]
    assert ck.find_checkpoint("model.pt", "pkg", wheel) == found
    assert ck.checkpoint_dir("pkg", wheel) == found.parent
    # the environment's folders come first, even in a clone
    assert ck.find_checkpoint("model.pt", "pkg", clone / "pkg") == found
    # the table key of a copy under a root is the clone's key
    assert ck.relative_key(found, clone) == "pkg/checkpoints/model.pt"
    assert ck.relative_key(shipped, clone) == "pkg/checkpoints/model.pt"
    assert ck.relative_key(own, clone) is None


def test_a_checkpoint_found_nowhere_names_every_folder_searched(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ck.ENV_CHECKPOINT_DIR, str(tmp_path / "env"))
    with pytest.raises(UserError) as err:
        ck.find_checkpoint("missing.pt", "pkg", tmp_path / "site" / "pkg", key="planner.params.checkpoint",
                           hint="train one")
    (line,) = err.value.lines  # one problem, one line
    assert line.startswith("planner.params.checkpoint: checkpoint missing.pt not found")
    assert str(tmp_path / "env" / "pkg" / "checkpoints") in line and str(tmp_path / "site" / "pkg" / "checkpoints") in line
    assert "JPPD_CHECKPOINT_DIR" in line and line.endswith("or train one")


def test_the_shipped_checkpoints_are_where_the_resolver_looks() -> None:
    # the clone's layout, which the manifest's keys and JPPD_CHECKPOINT_DIR roots share
    plugins = ROOT / "plugins"
    for package in ("jppd_joint", "jppd_ethucy"):
        files = sorted((plugins / package / "checkpoints").glob("*.pt"))
        assert files, package
        for f in files[:3]:
            assert ck.relative_key(f, plugins) == f"{package}/checkpoints/{f.name}"


@pytest.mark.needs("torch")
def test_a_shipped_checkpoint_copied_under_jppd_checkpoint_dir_is_verified_by_the_table(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from jppd_joint import checkpoint as jck
    from jppd_joint.planner import resolve_checkpoint

    src = ROOT / "plugins" / "jppd_joint" / "checkpoints" / "jppd.pt"
    copy = _tree(tmp_path, "jppd_joint", "jppd.pt", src.read_bytes())
    monkeypatch.setenv(ck.ENV_CHECKPOINT_DIR, str(tmp_path))
    assert resolve_checkpoint("jppd.pt") == copy
    assert jck.shipped_sha256(copy) == jck.sha256_of(src)
    copy.write_bytes(src.read_bytes()[:-1] + bytes([src.read_bytes()[-1] ^ 1]))  # one flipped bit
    copy.with_suffix(".pt.sha256").write_text(f"{jck.sha256_of(copy)}  jppd.pt\n")  # a matching sidecar
    with pytest.raises(UserError, match="shipped-checkpoint table"):
        jck.verify_checkpoint(copy)
