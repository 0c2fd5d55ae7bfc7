"""Packaging: the wheel and sdist of ``make dist`` install into a fresh venv and run quick.sispo; the
installer script; the desktop entry and the ``.sispo`` MIME type (under a temporary XDG_DATA_HOME).

The fresh venvs get their dependencies from this test's own venv through a ``.pth`` file (no downloads,
a few seconds), and the wheel with ``--no-deps``; what they import of SISPO Studio comes from the wheel
only, so missing package data (examples, shapes) fails here.
"""

from __future__ import annotations

import configparser
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest

from conftest import ROOT

PACKAGING = ROOT / "packaging"


def _clean_env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> dict[str, Path]:
    """``python -m build --no-isolation``: the sdist, then the wheel built from that sdist (as make dist)."""
    pytest.importorskip("build")
    out = tmp_path_factory.mktemp("dist")
    res = subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(out), str(ROOT)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    wheels, sdists = sorted(out.glob("*.whl")), sorted(out.glob("*.tar.gz"))
    assert len(wheels) == 1 and len(sdists) == 1
    return {"wheel": wheels[0], "sdist": sdists[0]}


def test_sdist_and_wheel_carry_the_resources(dist):
    examples = sorted(p.name for pattern in ("*.sispo", "*.oem", "*.aem", "*.tm", "*.bsp", "*.bc", "*.tsc", "*.tf")
                      for p in (ROOT / "resources" / "examples").glob(pattern))
    shapes = sorted(p.name for p in (ROOT / "resources" / "shapes").iterdir())
    names = zipfile.ZipFile(dist["wheel"]).namelist()
    resources = "sispo_studio/pipeline/_resources"
    assert sorted(Path(n).name for n in names if n.startswith(f"{resources}/examples/")) == examples
    assert sorted(Path(n).name for n in names if n.startswith(f"{resources}/shapes/")) == shapes
    for module in ("pipeline/executors/cluster.py", "pipeline/render/worker.py", "app/cli.py", "viewer/__init__.py"):
        assert f"sispo_studio/{module}" in names
    entry_points = zipfile.ZipFile(dist["wheel"]).read(
        next(n for n in names if n.endswith(".dist-info/entry_points.txt"))).decode()
    assert "sispo = sispo_studio.app.cli:main" in entry_points
    with tarfile.open(dist["sdist"]) as sdist:
        members = {Path(*Path(m).parts[1:]).as_posix() for m in sdist.getnames()}
    for path in ("resources/examples/quick.sispo", "requirements.lock", "setup.py", "docs/cluster.md",
                 "packaging/install.sh", "packaging/linux/sispo-studio.desktop"):
        assert path in members, path


def _fresh_venv(folder: Path) -> Path:
    """A venv without pip whose dependencies are this venv's site-packages (read through a .pth)."""
    subprocess.run([sys._base_executable, "-m", "venv", "--without-pip", str(folder)], check=True, timeout=120)
    python = folder / "bin" / "python"
    purelib = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    Path(purelib, "deps-from-test-venv.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return python


def test_wheel_installs_into_a_fresh_venv_and_runs_quick(dist, tmp_path):
    python = _fresh_venv(tmp_path / "venv")
    res = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                          "--no-index", "--force-reinstall", str(dist["wheel"])],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    work = tmp_path / "work"  # outside the source tree: nothing can come from the checkout
    work.mkdir()
    env = _clean_env()
    where = subprocess.run([python, "-c", "import sispo_studio.pipeline as p, sispo_studio.app as a; "
                            "print(p.__file__); print(a.__file__)"],
                           cwd=work, env=env, capture_output=True, text=True, check=True).stdout.split()
    assert all(path.startswith(str(tmp_path / "venv")) for path in where), where
    sispo = tmp_path / "venv" / "bin" / "sispo"
    res = subprocess.run([sispo, "--version"], cwd=work, env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == "sispo-studio 0.1.0", res.stderr
    res = subprocess.run([sispo, "examples", "ex"], cwd=work, env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert (work / "ex" / "quick.sispo").read_text() == (ROOT / "resources/examples/quick.sispo").read_text()
    res = subprocess.run([sispo, "--batch", "ex/quick.sispo", "--stages", "compress", "--cache", "cache", "-q"],
                         cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    manifest = json.loads((work / "ex" / "results" / "quick" / "manifest.json").read_text())
    assert [(s["name"], s["status"]) for s in manifest["stages"]] == [
        ("scene", "done"), ("render", "done"), ("compose", "done"), ("compress", "done")]
    assert manifest["stages"][1]["items_total"] == 40
    # a shipped shape model comes from the wheel's package data
    res = subprocess.run([sispo, "validate", "ex/quick.sispo"], cwd=work, env=env, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0 and 'encounter.distance = "20 km" -> 20000 m' in res.stdout, res.stderr
    res = subprocess.run([python, "-c", "from sispo_studio.pipeline.scene.shapes import RESOURCE_DIR, SHIPPED; "
                          "print(all((RESOURCE_DIR / f).is_file() for f in SHIPPED.values()), RESOURCE_DIR)"],
                         cwd=work, env=env, capture_output=True, text=True, check=True)
    assert res.stdout.startswith("True ") and str(tmp_path / "venv") in res.stdout


def test_wheel_installs_one_top_level_package_and_no_generic_names(dist, tmp_path):
    """``app``, ``pipeline`` and ``viewer`` are namespaced under ``sispo_studio``: nothing else at the top level,
    no absolute import of the three left in the installed modules, and none of them importable by itself."""
    wheel = zipfile.ZipFile(dist["wheel"])
    top = {name.split("/")[0] for name in wheel.namelist()}
    assert top == {"sispo_studio", "sispo_studio-0.1.0.dist-info"}, top
    left = [f"{name}: {line.strip()}" for name in wheel.namelist() if name.endswith(".py")
            for line in wheel.read(name).decode().splitlines()
            if line.lstrip().startswith(("from pipeline", "from app", "from viewer", "import pipeline", "import app",
                                         "import viewer"))]
    assert left == []
    rewritten = wheel.read("sispo_studio/app/cli.py").decode()
    assert "from sispo_studio.pipeline import cli" in rewritten
    # the same lines as the checkout: a traceback of the installed app points at the checkout's line numbers
    assert len(rewritten.splitlines()) == len((ROOT / "app" / "cli.py").read_text().splitlines())
    python = _fresh_venv(tmp_path / "venv")
    res = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                          "--no-index", "--force-reinstall", str(dist["wheel"])],  # the test venv's editable one
                         capture_output=True, text=True, timeout=300)            # is seen through the .pth
    assert res.returncode == 0, res.stderr
    probe = ("import importlib.util, json, sys; import sispo_studio.app.main_window, sispo_studio.viewer; "
             "print(json.dumps([[n, importlib.util.find_spec(n) is not None] for n in ('pipeline', 'app', 'viewer')]"
             " + [sorted(m for m in sys.modules if m.split('.')[0] in ('pipeline', 'app', 'viewer'))]))")
    res = subprocess.run([python, "-c", probe], cwd=tmp_path, env=_clean_env(QT_QPA_PLATFORM="offscreen"),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout) == [["pipeline", False], ["app", False], ["viewer", False], []]


def test_namespacing_refuses_a_plain_import_of_the_packages():
    import importlib.util

    spec = importlib.util.spec_from_file_location("sispo_setup", ROOT / "setup.py")
    source = (ROOT / "setup.py").read_text().split("\nsetup(")[0]  # the helpers, not the setup() call
    module = importlib.util.module_from_spec(spec)
    exec(compile(source, str(ROOT / "setup.py"), "exec"), module.__dict__)
    assert module.namespaced("from pipeline.cache import Cache\n    from viewer import x\nfrom pipelines import y\n") == (
        "from sispo_studio.pipeline.cache import Cache\n    from sispo_studio.viewer import x\nfrom pipelines import y\n")
    with pytest.raises(ValueError, match="use 'from pipeline... import"):
        module.namespaced("import pipeline.cache\n")


def _desktop_entry(path: Path) -> dict:
    parser = configparser.ConfigParser(interpolation=None)
    parser.optionxform = str
    parser.read(path)
    return dict(parser["Desktop Entry"])


def test_installer_script_sets_up_venv_command_and_desktop_entry(dist, tmp_path):
    home, share = tmp_path / "home", tmp_path / "share"
    env = _clean_env(HOME=str(home), XDG_DATA_HOME=str(share), PYTHON=sys._base_executable)
    res = subprocess.run(["bash", PACKAGING / "install.sh", "--from", dist["wheel"], "--prefix", tmp_path / "app",
                          "--bin-dir", tmp_path / "bin", "--reuse-site-packages", Path(sys.prefix)],
                         env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "sispo-studio 0.1.0" in res.stdout
    sispo = tmp_path / "bin" / "sispo"
    assert sispo.resolve() == (tmp_path / "app" / "venv" / "bin" / "sispo").resolve()
    entry = _desktop_entry(share / "applications" / "sispo-studio.desktop")
    assert entry["Exec"] == f"{tmp_path / 'app' / 'venv' / 'bin' / 'sispo'} %f"
    res = subprocess.run([sispo, "examples", str(tmp_path / "ex")], env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    res = subprocess.run([sispo, "validate", str(tmp_path / "ex" / "thesis_study_small.sispo")], env=env,
                         capture_output=True, text=True)
    assert res.returncode == 0 and "valid" in res.stdout, res.stderr


def test_desktop_entry_and_mime_type_install_and_uninstall(tmp_path):
    share = tmp_path / "share"
    fake = tmp_path / "venv" / "bin" / "sispo"
    fake.parent.mkdir(parents=True)
    fake.write_text("#!/bin/sh\nexit 0\n")  # the entry only needs an executable path
    fake.chmod(0o755)
    env = _clean_env(XDG_DATA_HOME=str(share))
    res = subprocess.run(["bash", PACKAGING / "install-desktop.sh", "--sispo", fake], env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    desktop = share / "applications" / "sispo-studio.desktop"
    entry = _desktop_entry(desktop)
    assert entry["Exec"] == f"{fake} %f" and entry["Icon"] == "sispo-studio"
    assert entry["MimeType"] == "application/x-sispo-project;"
    if shutil.which("desktop-file-validate"):
        check = subprocess.run(["desktop-file-validate", desktop], capture_output=True, text=True)
        assert check.returncode == 0 and not check.stdout.strip(), check.stdout
    icon = ElementTree.parse(share / "icons" / "hicolor" / "scalable" / "apps" / "sispo-studio.svg").getroot()
    assert icon.tag == "{http://www.w3.org/2000/svg}svg"
    mime = ElementTree.parse(share / "mime" / "packages" / "sispo-studio-mime.xml").getroot()
    ns = {"m": "http://www.freedesktop.org/standards/shared-mime-info"}
    assert mime.find("m:mime-type", ns).get("type") == "application/x-sispo-project"
    assert mime.find("m:mime-type/m:glob", ns).get("pattern") == "*.sispo"
    if shutil.which("update-mime-database"):  # the database really maps *.sispo to the type
        globs = (share / "mime" / "globs2").read_text()
        assert "application/x-sispo-project:*.sispo" in globs
    if shutil.which("update-desktop-database"):
        cache = (share / "applications" / "mimeinfo.cache").read_text()
        assert "application/x-sispo-project=sispo-studio.desktop;" in cache
    res = subprocess.run(["bash", PACKAGING / "install-desktop.sh", "--uninstall"], env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert not desktop.exists() and not (share / "mime" / "packages" / "sispo-studio-mime.xml").exists()
    if shutil.which("update-mime-database"):
        assert "sispo" not in (share / "mime" / "globs2").read_text()


def test_desktop_install_refuses_without_a_sispo_command(tmp_path):
    env = _clean_env(XDG_DATA_HOME=str(tmp_path / "share"), PATH="/usr/bin:/bin")
    res = subprocess.run(["bash", PACKAGING / "install-desktop.sh"], env=env, capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.strip() == "install-desktop: no sispo command found; pass --sispo /path/to/venv/bin/sispo"
    assert not (tmp_path / "share" / "applications").exists()
