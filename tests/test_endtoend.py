"""``benchmarks.endtoend``: the end-to-end comparison with PCL, run on a tiny cloud (its shape, not
its speed: tests never assert on time)."""

from __future__ import annotations

import json
import shutil

import pytest

from benchmarks import endtoend, render

HAS_PCL = shutil.which(endtoend.PCL) is not None


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    return endtoend.measure(2_000, tmp_path_factory.mktemp("endtoend"), repeats=2)


def _timed(entry: dict, repeats: int) -> None:
    assert entry["wall_s"] > 0 and len(entry["walls_s"]) == repeats
    assert min(entry["walls_s"]) <= entry["wall_s"] <= max(entry["walls_s"])
    assert entry["peak_rss_bytes"] > 1e6


def test_measure_returns_the_json_able_figures(result):
    assert json.loads(json.dumps(result)) == result
    assert result["points"] == 2_000 and result["repeats"] == 2
    assert result["input_bytes"]["ply"] > 12 * 2_000 and result["input_bytes"]["pcd"] > 12 * 2_000
    _timed(result["quatbatch"], 2)
    _timed(result["bare_import"], 2)
    # the command's output appears (its temporary file) before the process ends
    assert 0 < result["quatbatch"]["first_byte_s"] <= result["quatbatch"]["wall_s"]
    assert (
        result["rss_over_bare_bytes"] == result["quatbatch"]["peak_rss_bytes"] - result["bare_import"]["peak_rss_bytes"]
    )
    # the peak RSS is the command's own, not this test process's (which a forked child inherits)
    assert result["bare_import"]["peak_rss_bytes"] < result["quatbatch"]["peak_rss_bytes"]
    command = result["commands"]["quatbatch"]
    assert command[-5] == "rotate" and command[-4].endswith("cloud.ply") and command[-1] == "--quiet"
    assert result["versions"]["quatbatch"] and result["versions"]["warp-lang"]
    assert set(result["targets"]) == {"speedup_min", "rss_over_bare_max_bytes", "first_byte_max_s"}


def test_the_pcl_part(result):
    pcl = result["pcl"]
    assert pcl["found"] == HAS_PCL
    if not HAS_PCL:
        assert "not found" in pcl["reason"] and result["speedup"] is None and result["commands"]["pcl"] is None
        pytest.skip(f"pcl-tools is not installed ({endtoend.PCL} not on PATH): its figures are not measured")
    _timed(pcl, 2)
    assert pcl["reason"] is None
    assert result["speedup"] == pytest.approx(pcl["wall_s"] / result["quatbatch"]["wall_s"])
    # PCL's -quat is x, y, z, w: the same rotation as quatbatch's w, x, y, z
    qb_quat = result["commands"]["quatbatch"][-2].removeprefix("--quat=").split(",")
    assert result["commands"]["pcl"][-1].split(",") == qb_quat[1:] + qb_quat[:1]
    assert result["versions"]["pcl-tools"]


def test_markdown_renders_the_section(result):
    text = render._endtoend(result)
    assert text.splitlines()[0] == "## End to end against PCL"
    assert "| `quatbatch rotate` (binary PLY) |" in text
    assert ("| `pcl_transform_point_cloud` (binary PCD) |" in text) == HAS_PCL
    assert ("PCL skipped: " in text) == (not HAS_PCL)
    assert "RSS over a bare import" in text and "first output byte" in text
    without = {
        **result,
        "pcl": {"found": False, "reason": "pcl_transform_point_cloud not found on PATH"},
        "speedup": None,
    }
    assert "PCL skipped: pcl_transform_point_cloud not found on PATH." in render._endtoend(without)
