"""Open recordings in the native Rerun viewer, as a user would, and save a screenshot (PNG).

    python tools/viewer_screenshot.py OUT.png REC.rrd [REC.rrd ...] [--size 1600x1000]

Headless: the viewer runs under Xvfb (``xvfb-run``) on Mesa's software Vulkan driver (lavapipe):
``apt-get install xvfb mesa-vulkan-drivers`` (xdotool, if present, moves the pointer out of the way
so that no hover tooltip covers the map). Mesa's OpenGL driver (llvmpipe) does not work: the
viewer needs R32Float render targets. The viewer takes the screenshot itself once the recording
is loaded (``rerun --screenshot-to``), with the blueprint the recording carries: the view opens at
the end of the mission (the time panel follows the newest step).

`screenshot_stats` / `looks_loaded` tell a viewer that shows a mission from one that shows nothing
(tests/test_viewer_screenshot.py): the viewer's dark theme is nearly black where no data is drawn,
while the map view of a mission is mostly light (free space) with dark walls and coloured layers.
Measured at 1200x800 (a 12 s mission on ``small``; a recording with one text line): light pixels
29.6 % vs 1.1 %, luminance standard deviation 84 vs 22.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


def screenshot(
    out: Path, recordings: list[Path], *, size: str = "1600x1000", timeout_s: float = 180.0
) -> Path:
    for tool in ("xvfb-run", "Xvfb"):
        if shutil.which(tool) is None:
            raise RuntimeError(f"{tool} not found: apt-get install xvfb mesa-vulkan-drivers")
    rerun = Path(sys.executable).with_name("rerun")
    if not rerun.exists():
        rerun = Path(shutil.which("rerun") or "rerun")
    out.parent.mkdir(parents=True, exist_ok=True)
    w, h = size.split("x")
    env = dict(os.environ, WGPU_BACKEND="vulkan")
    env.setdefault("XDG_RUNTIME_DIR", tempfile.mkdtemp(prefix="xdg-"))
    viewer = f"{rerun} --window-size {size} --screenshot-to {out} " + " ".join(str(r) for r in recordings)
    pointer = "xdotool mousemove 0 0 2>/dev/null; " if shutil.which("xdotool") else ""
    # the pointer is moved out of the map while the viewer starts (it stays where Xvfb put it otherwise)
    script = f"({pointer}sleep 2; {pointer}) & exec {viewer}"
    proc = subprocess.run(
        ["xvfb-run", "-a", "-s", f"-screen 0 {w}x{h}x24", "sh", "-c", script],
        env=env, capture_output=True, text=True, timeout=timeout_s,
    )
    if proc.returncode != 0 or not out.exists():
        raise RuntimeError(f"the viewer did not save {out} (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    return out


LIGHT = 150  # luminance (0-255) above which a pixel counts as light
MIN_LIGHT_SHARE = 0.10  # a loaded mission: ~30 %; an empty view: ~1 % (text only)
MIN_LUMINANCE_STD = 45.0  # a loaded mission: ~84; an empty view: ~22


def screenshot_stats(png: Path) -> dict[str, float]:
    """Share of light pixels, luminance standard deviation and distinct colours (8 levels per channel)."""
    import numpy as np
    from PIL import Image

    rgb = np.asarray(Image.open(png).convert("RGB"), dtype=np.float64)
    lum = rgb @ np.array([0.299, 0.587, 0.114])
    colours = np.unique((rgb // 32).astype(np.uint8).reshape(-1, 3), axis=0)
    return {"light_share": float((lum > LIGHT).mean()), "luminance_std": float(lum.std()),
            "colours": float(len(colours)), "width": float(rgb.shape[1]), "height": float(rgb.shape[0])}


def looks_loaded(stats: dict[str, float]) -> bool:
    """Whether a screenshot shows data (a map), not only the viewer's empty dark panels."""
    return stats["light_share"] >= MIN_LIGHT_SHARE and stats["luminance_std"] >= MIN_LUMINANCE_STD


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path, help="PNG to write")
    p.add_argument("recordings", type=Path, nargs="+", help=".rrd files (one mission's merge into one view)")
    p.add_argument("--size", default="1600x1000", help="window size WxH in pixels")
    args = p.parse_args()
    print(screenshot(args.out, args.recordings, size=args.size))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
