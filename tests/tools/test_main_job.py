"""scripts/render_result.py (the main job's renderer) on a quick, low-quality Cornell box bake.

The bake runs through the command line (``python -m radiosity_addon bake``) and the render
in its own process, as scripts/main_job.sh does; the PNGs are decoded here with zlib and
numpy (no bpy in the test process), so the checks look at what was really written.
"""

from __future__ import annotations

import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
CORNELL = REPO / "sample_blends" / "cornell_box.blend"
RENDER = REPO / "scripts" / "render_result.py"
RES = 64
GAP = 8  # render_result.GAP

pytest.importorskip("bpy")
pytestmark = pytest.mark.skipif(not CORNELL.exists(), reason="sample_blends not built")


def read_png(path: Path) -> np.ndarray:
    """(H, W, C) uint8 of a non-interlaced 8-bit RGB/RGBA PNG."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    pos, idat, header = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
    w, h, depth, color, _comp, _filt, interlace = header
    assert depth == 8 and interlace == 0 and color in (2, 6), header
    ch = 3 if color == 2 else 4
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + w * ch)
    out = np.zeros((h, w * ch), np.int32)
    prev = np.zeros(w * ch, np.int32)
    for y in range(h):
        f, line = raw[y, 0], raw[y, 1:].astype(np.int32)
        row = np.zeros(w * ch, np.int32)
        for x in range(w * ch):
            a = row[x - ch] if x >= ch else 0
            b = prev[x]
            c = prev[x - ch] if x >= ch else 0
            if f == 0:
                pred = 0
            elif f == 1:
                pred = a
            elif f == 2:
                pred = b
            elif f == 3:
                pred = (a + b) // 2
            else:  # Paeth
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            row[x] = (line[x] + pred) & 0xFF
        out[y] = row
        prev = row
    return out.reshape(h, w, ch).astype(np.uint8)


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    v = v / 255.0
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def run(*args, timeout=300):
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("main_job")
    baked = tmp / "cornell_low.blend"
    proc = run("-m", "radiosity_addon", "bake", CORNELL, "-o", baked, "-q", "--allow-upgrade",
               "--gather-rays", 16, "--light-samples", 8, "--hemicube-resolution", 16,
               "--refinement-passes", 0, "--convergence", 0.01)
    assert proc.returncode == 0, proc.stderr
    out = tmp / "baked.png"
    proc = run(RENDER, baked, "--out", out, "--reference", CORNELL, "--resolution", RES,
               "--samples", 4, "--reference-samples", 16)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return {
        "baked": read_png(out),
        "reference": read_png(tmp / "baked_reference.png"),
        "both": read_png(tmp / "baked_side_by_side.png"),
        "stdout": proc.stdout,
        "tmp": tmp,
        "blend": baked,
    }


def _wall_means(img: np.ndarray):
    """Linear mean RGB of the middle of the left (red) and right (green) walls."""
    lin = srgb_to_linear(img[..., :3].astype(np.float64))
    h, w = lin.shape[:2]
    rows = slice(int(0.3 * h), int(0.7 * h))
    left = lin[rows, int(0.03 * w):int(0.17 * w)].reshape(-1, 3).mean(axis=0)
    right = lin[rows, int(0.83 * w):int(0.97 * w)].reshape(-1, 3).mean(axis=0)
    return left, right


def test_baked_render_shows_the_cornell_box(renders):
    img = renders["baked"]
    assert img.shape[:2] == (RES, RES)
    assert img[..., :3].max() > 200  # the light, at least, is bright
    assert (img[..., :3].reshape(-1, 3).max(axis=1) > 10).mean() > 0.8  # lit, not black
    left, right = _wall_means(img)
    assert left[0] > 2 * left[1] and left[0] > 2 * left[2], f"left wall not red: {left}"
    assert right[1] > 2 * right[0] and right[1] > 2 * right[2], f"right wall not green: {right}"
    assert left[0] / left[1] > right[0] / right[1]  # the red wall is redder than the green


def test_baked_and_path_traced_agree_roughly(renders):
    baked = srgb_to_linear(renders["baked"][..., :3].astype(np.float64))
    ref = srgb_to_linear(renders["reference"][..., :3].astype(np.float64))
    ratio = baked.mean() / ref.mean()
    assert 0.8 < ratio < 1.2, ratio  # low-quality bake, 16 spp reference
    for ours, theirs in zip(_wall_means(renders["baked"]), _wall_means(renders["reference"]),
                            strict=True):
        assert np.allclose(ours, theirs, rtol=0.25, atol=0.01), (ours, theirs)
    assert "ratio" in renders["stdout"]


def test_side_by_side_is_the_two_renders(renders):
    both = renders["both"]
    assert both.shape[:2] == (RES, 2 * RES + GAP)
    assert np.array_equal(both[:, :RES, :3], renders["baked"][..., :3])
    assert np.array_equal(both[:, RES + GAP:, :3], renders["reference"][..., :3])
    assert both[:, RES:RES + GAP, :3].max() == 0


def test_missing_attribute_is_an_error(renders):
    proc = run(RENDER, renders["blend"], "--out", renders["tmp"] / "x.png",
               "--attribute", "NoSuchAttribute", "--resolution", 16, "--samples", 1)
    assert proc.returncode == 1
    assert "NoSuchAttribute" in proc.stderr
    assert not (renders["tmp"] / "x.png").exists()
