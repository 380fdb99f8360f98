"""The plant FMU in a non-Python host (a small C program), with libpython preloaded as the README says."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sysconfig
import zipfile
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")]
HERE = Path(__file__).resolve().parent


def test_c_host_runs_the_plant_with_libpython_preloaded(fmus, tmp_path):
    exe = tmp_path / "host"
    subprocess.run(["gcc", "-o", str(exe), str(HERE / "c_host" / "host.c"), "-ldl"], check=True)
    with zipfile.ZipFile(fmus / "MwipPlant.fmu") as zf:
        zf.extractall(tmp_path / "plant")
    md = (tmp_path / "plant" / "modelDescription.xml").read_text()
    guid = re.search(r'guid="([^"]+)"', md).group(1)
    vr = re.search(r'name="theta_b" valueReference="(\d+)"', md).group(1)
    args = [
        str(exe),
        str(tmp_path / "plant" / "binaries" / "linux64" / "MwipPlant.so"),
        guid,
        (tmp_path / "plant" / "resources").as_uri(),
        vr,
    ]
    without = subprocess.run(args, capture_output=True, text=True, env={"PATH": os.environ["PATH"]})
    assert without.returncode != 0 and "undefined symbol" in without.stdout
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    if not libpython.exists():
        pytest.skip(f"this Python has no shared libpython ({libpython})")
    env = {"PATH": os.environ["PATH"], "LD_PRELOAD": str(libpython)}
    p = subprocess.run(args, capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "the body has fallen" in p.stdout  # u = 0: the logger reached the C host
    assert "theta_b(1 s) = -1.570796327" in p.stdout
