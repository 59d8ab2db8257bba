"""The installed package, not the checkout: build the wheel, install it into a fresh virtual
environment outside the repository and run ``irl`` from there.

The fresh environment gets the project's dependencies from the running environment's
site-packages through a ``.pth`` line. A directory added by a ``.pth`` line is a plain
``sys.path`` entry whose own ``.pth`` files are not processed, so setuptools' editable finder
(``__editable__*.pth``) of an editable install there stays out: ``irl`` can only come from the
wheel."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

from tests.conftest import free_port_block

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ["core", "messages", "services", "tools", "deploy", "pyproject.toml", "README.md"]

pytestmark = pytest.mark.slow


def _version(v: str) -> tuple[int, ...]:
    return tuple(int(p) for p in re.findall(r"\d+", v)[:3])


def _setuptools_can_build() -> bool:
    """Whether the running environment's setuptools meets ``build-system.requires``, so the
    wheel builds without an isolated build environment (and without a package index)."""
    requires = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"]
    need = next((m.group(1) for r in requires
                 if (m := re.fullmatch(r"setuptools\s*>=\s*([\d.]+)", r.strip()))), "0")
    try:
        return _version(metadata.version("setuptools")) >= _version(need)
    except metadata.PackageNotFoundError:
        return False


def _run(cmd: list[str], cwd: Path, env: dict | None = None, timeout: float = 120):
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{cmd} exited {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> tuple[Path, dict]:
    """A fresh venv holding the wheel, and the environment to run its commands in."""
    tmp = tmp_path_factory.mktemp("wheel")
    # Build from a copy: an in-tree build would write build/ and *.egg-info into the checkout.
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build", "certs")
    for name in SOURCES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=ignore)
        else:
            shutil.copy2(p, src / name)
    dist = tmp / "dist"
    isolation = ["--no-build-isolation"] if _setuptools_can_build() else []
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", *isolation,
          "-w", str(dist), str(src)], cwd=tmp, timeout=300)
    (wheel,) = dist.glob("intensive_rl-*.whl")

    env_dir = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], cwd=tmp)
    py = env_dir / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
          str(wheel)], cwd=tmp)
    purelib = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                   cwd=tmp).stdout.strip()
    deps = sysconfig.get_paths()["purelib"]  # the running environment's: the dependencies
    (Path(purelib) / "_irl_test_deps.pth").write_text(deps + "\n")

    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV")}
    env["PATH"] = f"{env_dir / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["VIRTUAL_ENV"] = str(env_dir)
    return env_dir, env


def test_irl_help(venv, tmp_path):
    env_dir, env = venv
    r = _run([str(env_dir / "bin" / "irl"), "--help"], cwd=tmp_path, env=env)
    assert "launch" in r.stdout and "replay" in r.stdout


def test_imports_come_from_the_wheel(venv, tmp_path):
    env_dir, env = venv
    code = ("import sys, irl, irl.core, irl.messages, irl.services, irl.tools, irl.deploy\n"
            "print(irl.tools.__file__)\n"
            "for m in (irl.core, irl.messages, irl.services, irl.deploy): print(m.__file__)\n"
            "for p in irl.__path__: print(p)\n")
    r = _run([str(env_dir / "bin" / "python"), "-c", code], cwd=tmp_path, env=env)
    paths = [Path(line) for line in r.stdout.split()]
    assert paths[0].name == "__init__.py" and paths[0].parent.name == "tools"
    for p in paths:
        assert p.is_relative_to(env_dir), f"{p} is not in the fresh venv"
        assert not p.is_relative_to(ROOT), f"{p} is in the checkout"


def test_profiles_and_zenoh_configs_ship(venv, tmp_path):
    env_dir, env = venv
    code = "import irl.deploy as d; print(d.PROFILE_DIR); print(d.ZENOH_DIR)"
    r = _run([str(env_dir / "bin" / "python"), "-c", code], cwd=tmp_path, env=env)
    profiles, zenoh = (Path(line) for line in r.stdout.split())
    assert profiles.is_relative_to(env_dir) and zenoh.is_relative_to(env_dir)
    assert (profiles / "cartpole-irawc.toml").is_file()
    assert {p.name for p in (ROOT / "deploy" / "profiles").glob("*.toml")} == {
        p.name for p in profiles.glob("*.toml")}
    for name in ["embedded.json5", "router.json5", "client.json5", "make-certs.sh",
                 *(f"tls/{s}.json5" for s in
                   ("router", "plant", "explorer", "learner", "recorder", "launcher"))]:
        assert (zenoh / name).is_file(), name


def test_lockstep_launch_from_the_wheel(venv, tmp_path):
    env_dir, env = venv
    rec = tmp_path / "rec"
    r = _run([str(env_dir / "bin" / "irl"), "launch", "--trials", "3", "--until", "off",
              "--recordings", str(rec), "--base-port", str(free_port_block())],
             cwd=tmp_path, env=env, timeout=90)
    assert re.search(r"^trial\s+3/3\b", r.stdout, re.M), r.stdout
    assert len(list(rec.glob("*.mcap"))) == 1
