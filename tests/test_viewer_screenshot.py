"""A recording opened in the native Rerun viewer shows the mission (issue 21), checked on the
screenshot the viewer itself saves (tools/viewer_screenshot.py: Xvfb + Mesa's lavapipe Vulkan),
not on a process that merely started: the picture must hold the light map among the viewer's dark
panels. Skipped, with the reason, where Xvfb or lavapipe is not installed.
"""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from common.mission.config import MissionConfig
from common.mission.runner import run_mission
from services.viz.mission_observer import RerunMissionObserver

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    path = ROOT / "tools" / "viewer_screenshot.py"
    spec = importlib.util.spec_from_file_location("viewer_screenshot", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _missing() -> str | None:
    for tool in ("xvfb-run", "Xvfb"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (apt-get install xvfb)"
    icds = [Path("/usr/share/vulkan/icd.d"), Path("/etc/vulkan/icd.d")]
    if not any(d.is_dir() and any(d.glob("lvp_icd*.json")) for d in icds):
        return "Mesa's lavapipe Vulkan driver is not installed (apt-get install mesa-vulkan-drivers)"
    return None


def test_the_checker_tells_an_empty_viewer_from_a_map(tmp_path: Path) -> None:
    tool = _tool()
    rng = np.random.default_rng(0)
    dark = np.full((200, 300, 3), 18, np.uint8)  # the viewer's panels
    dark[10:14, 20:120] = 230  # a line of text
    Image.fromarray(dark).save(tmp_path / "empty.png")
    empty = tool.screenshot_stats(tmp_path / "empty.png")
    assert empty["light_share"] < 0.01 and not tool.looks_loaded(empty)
    shown = dark.copy()
    shown[20:170, 20:220] = (200, 225, 200)  # free space
    shown[20:170:15, 20:220] = 30  # walls
    shown[60:80, 50:90] = rng.integers(0, 255, (20, 40, 3))  # coloured layers
    Image.fromarray(shown).save(tmp_path / "map.png")
    stats = tool.screenshot_stats(tmp_path / "map.png")
    assert stats["light_share"] > 0.3 and tool.looks_loaded(stats)


def test_a_recording_in_the_native_viewer_shows_the_map(tmp_path: Path) -> None:
    missing = _missing()
    if missing:
        pytest.skip(missing)
    rrd = tmp_path / "mission.rrd"
    run_mission(MissionConfig(max_time_s=12.0, seed=1), observers=(RerunMissionObserver(rrd),))
    tool = _tool()
    png = tool.screenshot(tmp_path / "viewer.png", [rrd], size="1200x800", timeout_s=240.0)
    stats = tool.screenshot_stats(png)
    assert stats["width"] >= 1200 and stats["height"] >= 800, stats
    assert tool.looks_loaded(stats), stats  # the map drawn, not only the dark panels
    assert stats["colours"] >= 60, stats  # map, walls, graph, path and plots, not two tones
