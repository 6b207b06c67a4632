"""What a 3D viewer panel shows, read from browser screenshots of its canvas (for the report and the
serve viewer tests): the hand and the object each change pixels against the canvas without them."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image


def canvas_shot(page, panel: int = 0) -> np.ndarray:
    """(H, W, 3) uint8 screenshot of panel ``panel``'s canvas (scrolled into view first)."""
    rect = page.evaluate(f"""(() => {{ const c = RagraspViewer.panels[{panel}].canvas; c.scrollIntoView();
        const r = c.getBoundingClientRect();
        return {{x: r.x + window.scrollX, y: r.y + window.scrollY, width: r.width, height: r.height}}; }})()""")
    return np.asarray(Image.open(io.BytesIO(page.screenshot(rect))).convert("RGB"))


def changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pixels that differ by more than anti-aliasing noise."""
    return np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 24


def assert_shows_hand_and_object(page, panel: int = 0) -> dict[str, float]:
    """Screenshots with everything, without the hand, and without both: the hand's pixels and the object's
    each cover a visible part of the canvas, and the empty canvas is the plain background. Returns the
    fractions of the canvas each covers."""
    full = canvas_shot(page, panel)
    page.evaluate(f"RagraspViewer.panels[{panel}].setVisible('hand', false)")
    no_hand = canvas_shot(page, panel)
    page.evaluate(f"RagraspViewer.panels[{panel}].setVisible('object', false)")
    empty = canvas_shot(page, panel)
    page.evaluate(f"RagraspViewer.panels[{panel}].setVisible('hand', true); RagraspViewer.panels[{panel}].setVisible('object', true)")
    assert empty.reshape(-1, 3).std(axis=0).max() < 2.0, "the canvas without hand and object is not plain background"
    hand, obj = changed(full, no_hand).mean(), changed(no_hand, empty).mean()
    assert hand > 0.01, f"the hand covers {hand:.4f} of the canvas"
    assert obj > 0.01, f"the object covers {obj:.4f} of the canvas"
    return {"hand": float(hand), "object": float(obj)}
