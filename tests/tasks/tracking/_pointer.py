"""A mouse pointer for headless tracking sessions (SDL's dummy video driver has no pointer to
move: ``pygame.mouse.get_pos`` stays at the window's corner, outside the workspace).

:class:`Pointer` stands in for ``pygame.mouse.get_pos``: the hand on a circle of 2 cm at
0.5 Hz around the window's centre, one step per read.  :data:`LAUNCHER` is the ``python -c``
program that runs the real ``motorlab`` command line with that pointer installed, for the
tests that run ``motorlab run`` as a separate process.
"""

from __future__ import annotations

import math

#: Defaults of the tracking protocol's display section (``TrackingDisplay``).
WIDTH_PX, HEIGHT_PX, PIXELS_PER_M = 1280, 720, 2500.0


class Pointer:
    """The hand on a circle of 2 cm at 0.5 Hz, in window pixels (the loop's clock: one read a
    tick at ``rate_hz``)."""

    def __init__(self, rate_hz: float, *, width_px: int = WIDTH_PX, height_px: int = HEIGHT_PX,
                 pixels_per_m: float = PIXELS_PER_M) -> None:  # fmt: skip
        self.rate_hz, self.reads = float(rate_hz), 0
        self.width_px, self.height_px, self.pixels_per_m = width_px, height_px, pixels_per_m

    def __call__(self) -> tuple[int, int]:
        t = self.reads / self.rate_hz
        self.reads += 1
        x, y = 0.02 * math.cos(math.pi * t), 0.02 * math.sin(math.pi * t)
        return (round(self.width_px / 2 + x * self.pixels_per_m),
                round(self.height_px / 2 - y * self.pixels_per_m))  # fmt: skip


#: ``python -c LAUNCHER TESTS_DIR RATE_HZ ARGS...`` (TESTS_DIR: the ``tests`` folder): ``motorlab ARGS`` with :class:`Pointer`
#: as the mouse (the command's own ``main()``: its parsing, exit codes and messages).
LAUNCHER = """
import sys
sys.path.insert(0, sys.argv[1])
import pygame
from tasks.tracking._pointer import Pointer
pygame.mouse.get_pos = Pointer(float(sys.argv[2]))
sys.argv = ["motorlab", *sys.argv[3:]]
from motorlab.cli.main import main
main()
"""
