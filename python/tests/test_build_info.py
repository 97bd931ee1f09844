"""densevo.build_info(), densevo.set_kernels() and `densevo --version`: the kernels reported are
the ones that run, the choice can be forced, and both kernel sets give the same pose."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import densevo
from densevo import synth
from densevo.cli import main


def test_build_info_reports_a_consistent_build():
    info = densevo.build_info()
    assert set(info) >= {"kernels", "cpu_features", "compiler", "march", "simd_built", "avx2_usable"}
    assert info["kernels"] in ("generic", "avx2+fma")
    assert info["simd_built"] in ("", "avx2+fma")
    assert info["march"]  # "default" for the baseline build
    assert isinstance(info["compiler"], str) and info["compiler"]
    # AVX2 usable means built and supported by this CPU, and is what the automatic choice takes
    # (unless the environment asks for the generic kernels).
    features = info["cpu_features"].split()
    if info["avx2_usable"]:
        assert info["simd_built"] == "avx2+fma" and {"avx", "avx2", "fma"} <= set(features)
    expected = "avx2+fma" if info["avx2_usable"] and os.environ.get("DENSEVO_KERNELS") != "generic" else "generic"
    assert info["kernels"] == expected


def test_set_kernels_forces_the_choice_and_rejects_bad_names():
    try:
        densevo.set_kernels("generic")
        assert densevo.build_info()["kernels"] == "generic"
        with pytest.raises(ValueError, match="generic"):
            densevo.set_kernels("sse9")
        assert densevo.build_info()["kernels"] == "generic"
        if not densevo.build_info()["avx2_usable"]:
            with pytest.raises(ValueError, match="avx2"):
                densevo.set_kernels("avx2+fma")
    finally:
        densevo.set_kernels("auto")


def test_environment_variable_selects_the_generic_kernels():
    env = dict(os.environ, DENSEVO_KERNELS="generic")
    out = subprocess.run([sys.executable, "-c", "import densevo; print(densevo.build_info()['kernels'])"],
                         env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "generic"


def test_version_prints_the_kernels(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    info = densevo.build_info()
    assert out.startswith(f"densevo {densevo.__version__}\n")
    assert f"kernels: {info['kernels']}" in out
    assert info["compiler"] in out


def test_generic_and_avx2_kernels_give_the_same_pose():
    if not densevo.build_info()["avx2_usable"]:
        pytest.skip("the AVX2/FMA kernels are not built or this CPU cannot run them")
    pair = synth.render_pair(np.array([0.03, 0.02, -0.03, np.radians(-2.0), np.radians(2.5), np.radians(1.0)]),
                             noise=True, seed=3)
    c = pair["camera"]
    cam = densevo.PinholeCamera(c.fx, c.fy, c.cx, c.cy, c.width, c.height)
    poses = {}
    try:
        for kernels in ("generic", "avx2+fma"):
            densevo.set_kernels(kernels)
            ref = densevo.RgbdFrame(pair["ref_rgb"], pair["ref_depth"], cam)
            cur = densevo.RgbdFrame(pair["cur_rgb"], pair["cur_depth"], cam)
            r = densevo.align(ref, cur)
            assert r.ok, (kernels, r)
            poses[kernels] = r.T_cur_ref
    finally:
        densevo.set_kernels("auto")
    d = densevo.se3_log(np.linalg.inv(poses["generic"]) @ poses["avx2+fma"])
    assert np.linalg.norm(d) < 1e-6, d
    # Both found the motion (a comparison of two real results).
    e = densevo.se3_log(np.linalg.inv(pair["T_cur_ref"]) @ poses["generic"])
    assert np.linalg.norm(e) < 5e-3, e
