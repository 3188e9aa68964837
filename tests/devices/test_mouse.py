"""MouseDevice: pointer pixels to metres, finite-difference velocity, no force."""

from __future__ import annotations

import os

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

from types import SimpleNamespace

import pygame
import pytest

from motorlab.devices.base import Device, TrialInfo
from motorlab.devices.mouse import MouseDevice
from motorlab.errors import DeviceError

SETTINGS = SimpleNamespace(width_px=1280, height_px=720, pixels_per_m=2500.0)
INFO = TrialInfo(participant="p01", seating="1", run=1, kind="learning", duration_s=10.0,
                 rate_hz=500.0)  # fmt: skip


@pytest.fixture
def window():
    pygame.display.init()
    pygame.display.set_mode((SETTINGS.width_px, SETTINGS.height_px))
    yield
    pygame.display.quit()


@pytest.fixture
def pointer(monkeypatch):
    pos = [640, 360]
    monkeypatch.setattr(pygame.mouse, "get_pos", lambda: (pos[0], pos[1]))
    return pos


def test_is_a_device():
    assert isinstance(MouseDevice(SETTINGS), Device)
    caps = MouseDevice(SETTINGS).capabilities
    assert caps.realtime and caps.needs_window and not caps.has_motors


def test_position_and_velocity(window, pointer):
    dev = MouseDevice(SETTINGS, velocity_filter_s=0.0)
    dev.start_trial(INFO)
    s0 = dev.read(0.0)
    assert s0.x_m == 0.0 and s0.v_m_s == 0.0  # centre of the window is x = 0
    pointer[0] = 640 + 50  # 50 px / 2500 px/m = 0.02 m to the right
    s1 = dev.read(0.01)
    assert s1.x_m == pytest.approx(0.02)
    assert s1.v_m_s == pytest.approx(0.02 / 0.01)
    pointer[0] = 640 - 25
    s2 = dev.read(0.02)
    assert s2.x_m == pytest.approx(-0.01)
    assert s2.v_m_s == pytest.approx(-0.03 / 0.01)
    assert s2.y_m == 0.0 and s2.vy_m_s == 0.0


def test_filtered_velocity_settles_on_a_steady_drag(window, pointer):
    dev = MouseDevice(SETTINGS, velocity_filter_s=0.02)
    dev.start_trial(INFO)
    for i in range(200):  # 1 px per 2 ms tick = 0.2 m/s
        pointer[0] = 640 + i
        state = dev.read(i * 0.002)
    assert state.v_m_s == pytest.approx(1 / 2500 / 0.002, rel=1e-6)


def test_write_records_the_force_only(window, pointer):
    dev = MouseDevice(SETTINGS)
    dev.start_trial(INFO)
    dev.write(3.5, -1.0)
    assert (dev.requested_fx_n, dev.requested_fy_n) == (3.5, -1.0)
    dev.end_trial()
    dev.close()
    dev.close()


def test_needs_a_window(pointer):
    pygame.display.quit()
    with pytest.raises(DeviceError, match="window"):
        MouseDevice(SETTINGS).start_trial(INFO)


def test_rejects_bad_settings():
    with pytest.raises(DeviceError, match="pixels_per_m"):
        MouseDevice(SimpleNamespace(width_px=100))
