"""A first run in a fresh environment reports the loop's speed, not the compiler's.

numba compiles the kernels at their first call; ``telerobot run`` leaves that time out of
``wall_s`` and ``realtime_factor`` and reports it as ``jit_s`` (telerobot.runtime.jit_clock).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


def _run(out, cache) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    args = ["run", "tracking", "--set", "duration_s=4", "--no-figures", "-q", "--out", str(out)]
    r = subprocess.run([sys.executable, "-m", "telerobot", *args], env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.slow
def test_first_run_in_a_fresh_cache_reports_the_loop_not_the_compile(tmp_path):
    cache = tmp_path / "numba-cache"  # empty: every kernel compiles in the first run
    first = _run(tmp_path / "first", cache)
    second = _run(tmp_path / "second", cache)
    assert first["jit_s"] > 1.0, f"the first run compiled nothing? {first['jit_s']}"
    assert second["jit_s"] < 0.5 * first["jit_s"], (first["jit_s"], second["jit_s"])
    # the compile is not in the loop's wall time (counted, it would add all of jit_s)
    assert first["wall_s"] < second["wall_s"] + 0.5 * first["jit_s"], (first["wall_s"], second["wall_s"])
    # With the compile counted, the first run's factor would be ~20x below the second's
    # (4 s of sim against 20-40 s of jit here); this host's speed alone moves it by up to
    # 2x between two runs a minute apart, so the band is 0.4-2.5, not 0.8-1.25.
    ratio = first["realtime_factor"] / second["realtime_factor"]
    assert 0.4 <= ratio <= 2.5, (
        f"first run {first['realtime_factor']:.2f}x real time, second {second['realtime_factor']:.2f}x "
        f"(jit {first['jit_s']:.1f} s left out)"
    )
