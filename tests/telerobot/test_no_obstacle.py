"""With no obstacle the figures say so: no 10 m sentinel shown as a measured distance."""

from __future__ import annotations

import numpy as np
import pytest

from common.messages import NO_OBSTACLE_DISTANCE_M, SlaveState
from telerobot.runtime.inproc import InProcessRuntime


@pytest.mark.slow
def test_report_says_no_obstacle_when_the_scene_has_none(tmp_path):
    from common import scenario
    from telerobot.cli.report import write_report

    sc = scenario.load("idle", ["duration_s=0.3"])
    res = InProcessRuntime(sc).run(tmp_path / "run")
    m = write_report(res.recording, tmp_path / "report")
    assert "min_distance_m" not in m  # nothing measured ...
    text = (tmp_path / "report" / "report.md").read_text()
    assert "| min_distance_m | no obstacle |" in text  # ... and the report says why
    assert f"{NO_OBSTACLE_DISTANCE_M:g}" not in text.split("min_distance_m")[1].split("\n")[0]


def test_view_overlay_says_no_obstacle_for_the_sentinel_and_mm_otherwise():
    from telerobot.viz.scene_pose import SceneState

    for d, shown in ((NO_OBSTACLE_DISTANCE_M, "no obstacle"), (0.163, "163 mm")):
        st = SceneState()
        st.set("slave/state", SlaveState(t=1.0, d=d, x_e=np.zeros(3), x_d=np.zeros(3)).stamped(1, 1))
        labels, values = st.overlay()
        row = dict(zip(labels.split("\n"), values.split("\n")))
        assert row["d"] == shown
