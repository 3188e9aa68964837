"""The reaching frame: where start, target and cursor are drawn, and in which colour."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
pygame = pytest.importorskip("pygame")

from _reaching import ROOT  # noqa: E402

from motorlab.session.display import (  # noqa: E402
    _CURSOR_COLOUR,
    _GO_COLOUR,
    _TARGET_COLOUR,
    reach_to_px,
    render_reach_frame,
)
from motorlab.session.display import _get as setting  # noqa: E402
from motorlab.tasks import load_protocol  # noqa: E402


@pytest.fixture(scope="module")
def settings():
    return load_protocol(ROOT / "protocols" / "reaching-rotation.yaml", task="reaching").display


def test_the_plane_maps_onto_the_window_with_y_up(settings):
    w, h, ppm = settings.width_px, settings.height_px, settings.pixels_per_m  # 1280x720, 3000
    assert reach_to_px((0.0, 0.0), settings) == (w // 2, h // 2)
    assert reach_to_px((0.05, 0.02), settings) == (w // 2 + 150, h // 2 - 60)
    # a wild or missing value draws near the window, never fails
    assert reach_to_px((1e9, float("nan")), settings) == (2 * w, h // 2)
    assert ppm == 3000


@pytest.mark.parametrize("go", [False, True])
def test_target_cursor_and_start_are_drawn_where_they_are(settings, go):
    surface = pygame.Surface((settings.width_px, settings.height_px))
    target, cursor = (0.0566, 0.0566), (-0.02, 0.01)
    render_reach_frame(surface, start_m=(0.0, 0.0), target_m=target, cursor_m=cursor,
                       start_radius_m=0.004, target_radius_m=0.005, settings=settings, go=go,
                       message="Good", status="reach 1 of 9")  # fmt: skip
    colour = tuple(surface.get_at(reach_to_px(target, settings)))[:3]
    assert colour == (_GO_COLOUR if go else _TARGET_COLOUR)
    assert tuple(surface.get_at(reach_to_px(cursor, settings)))[:3] == _CURSOR_COLOUR
    # the start circle is an outline: its centre shows the background
    background = tuple(setting(settings, "background"))
    assert tuple(surface.get_at(reach_to_px((0.0, 0.0), settings)))[:3] == background


def test_a_hidden_target_and_cursor_are_not_drawn(settings):
    surface = pygame.Surface((settings.width_px, settings.height_px))
    render_reach_frame(surface, start_m=(0.0, 0.0), target_m=None, cursor_m=None,
                       start_radius_m=0.004, target_radius_m=0.005, settings=settings)  # fmt: skip
    background = tuple(setting(settings, "background"))
    for point in ((0.0566, 0.0566), (-0.02, 0.01)):
        assert tuple(surface.get_at(reach_to_px(point, settings)))[:3] == background
