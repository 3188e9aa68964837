"""Fixtures of the tracking tests: the simulated vendor libraries (tests/devices/vendor)."""

from devices.vendor.fixtures import fd_sdk, openhaptics_lib  # noqa: F401
