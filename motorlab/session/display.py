"""The participant's window: two blocks joined by a spring and a damper, feedback, screens.

:func:`render_frame` draws one trial frame onto any pygame surface and :func:`render_screen` a
between-trial screen; :class:`Display` owns the window, turns key presses into actions and saves
PNGs.  Everything runs headless with ``SDL_VIDEODRIVER=dummy`` (``Display(headless=True)`` sets
it).  The geometry is in :func:`frame_layout`, a pure function, so the runner and the tests
know where every block is drawn.

Visual scaling: x in metres times ``pixels_per_m``.  At rest block 1 (the handle) sits
``spring_rest_px / 2`` left of the window centre and block 2 as far right of it; each block
moves by its own displacement.
"""

from __future__ import annotations

import os
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame

from motorlab.errors import ProtocolError, SessionError

#: Actions :meth:`Display.poll_keys` reports.
NEXT = "next"
PAUSE = "pause"
ABORT = "abort"

_KEYS = {
    pygame.K_SPACE: NEXT,
    pygame.K_RETURN: NEXT,
    pygame.K_p: PAUSE,
    pygame.K_ESCAPE: ABORT,
    pygame.K_q: ABORT,
}

Colour = tuple[int, int, int]


@dataclass(frozen=True)
class DisplaySettings:
    """Window and visual scaling (the protocol's ``display`` section has the same fields).

    Attributes
    ----------
    width_px, height_px : int
        Window size, px.
    pixels_per_m : float
        Visual scaling of x, px per m.
    block_width_px, block_height_px : int
        Size of each block, px.
    spring_rest_px : int
        Horizontal distance between the two block centres at rest, px.
    background, block1_colour, block2_colour, spring_colour, text_colour : RGB tuples
    """

    width_px: int = 1280
    height_px: int = 720
    pixels_per_m: float = 2500.0
    block_width_px: int = 70
    block_height_px: int = 70
    spring_rest_px: int = 260
    background: Colour = (246, 244, 239)
    block1_colour: Colour = (38, 94, 176)
    block2_colour: Colour = (214, 110, 36)
    spring_colour: Colour = (60, 60, 66)
    text_colour: Colour = (32, 32, 36)


_DEFAULTS = DisplaySettings()
_GOOD_COLOUR = (28, 128, 64)
_MUTED_COLOUR = (120, 120, 126)
_RAIL_COLOUR = (200, 196, 188)


def _get(settings: object, field: str):
    value = getattr(settings, field, None)
    return getattr(_DEFAULTS, field) if value is None else value


@dataclass(frozen=True)
class FrameLayout:
    """Where :func:`render_frame` draws things, in integer pixels (pygame coordinates)."""

    block1: pygame.Rect
    block2: pygame.Rect
    rail_y: int
    rest1_x: int
    rest2_x: int


def frame_layout(x1_m: float, x2_m: float, settings: object) -> FrameLayout:
    """Rectangles of block 1 and block 2 for hand position ``x1_m`` and block position ``x2_m``.

    Centres: ``width/2 -+ spring_rest_px/2 + x * pixels_per_m``; both blocks sit on a rail a
    little below the window's middle.
    """
    width = int(_get(settings, "width_px"))
    height = int(_get(settings, "height_px"))
    ppm = float(_get(settings, "pixels_per_m"))
    bw = int(_get(settings, "block_width_px"))
    bh = int(_get(settings, "block_height_px"))
    rest = float(_get(settings, "spring_rest_px"))
    cx = width / 2.0
    rail_y = round(height * 0.58)
    rest1 = cx - rest / 2.0
    rest2 = cx + rest / 2.0
    # Clamp far-off positions so a wild value draws at the window's edge instead of failing.
    lo, hi = -4.0 * width, 5.0 * width
    c1 = min(max(rest1 + x1_m * ppm, lo), hi) if x1_m == x1_m else rest1
    c2 = min(max(rest2 + x2_m * ppm, lo), hi) if x2_m == x2_m else rest2
    r1 = pygame.Rect(round(c1 - bw / 2.0), rail_y - bh, bw, bh)
    r2 = pygame.Rect(round(c2 - bw / 2.0), rail_y - bh, bw, bh)
    return FrameLayout(r1, r2, rail_y, round(rest1), round(rest2))


_FONTS: dict[int, pygame.font.Font] = {}


def _font(size_px: int) -> pygame.font.Font:
    if not pygame.font.get_init():
        pygame.font.init()
    font = _FONTS.get(size_px)
    if font is None:
        font = _FONTS[size_px] = pygame.font.Font(None, size_px)  # pygame's bundled font
    return font


def _text(surface, text: str, size_px: int, colour: Colour, *, center=None, topleft=None):
    image = _font(size_px).render(text, True, colour)
    rect = image.get_rect()
    if center is not None:
        rect.center = center
    else:
        rect.topleft = topleft
    surface.blit(image, rect)
    return rect


def _spring(surface, colour: Colour, x0: int, x1: int, y: int, *, coils: int = 6, half_h: int = 8):
    """A zig-zag from x0 to x1 at height y, with short straight leads at both ends."""
    length = x1 - x0
    lead = min(12, max(length // 8, 0))
    a, b = x0 + lead, x1 - lead
    points = [(x0, y), (a, y)]
    n = 2 * coils
    for i in range(1, n):
        points.append((a + (b - a) * i / n, y + (half_h if i % 2 else -half_h)))
    points += [(b, y), (x1, y)]
    pygame.draw.lines(surface, colour, False, points, 3)


def _damper(surface, colour: Colour, x0: int, x1: int, y: int, *, half_h: int = 8):
    """A dashpot: a cylinder hanging off x1's side, a piston rod from x0 reaching into it."""
    length = x1 - x0
    cyl_len = max(int(length * 0.45), 12)
    closed_x = x1 - max(length // 10, 4)
    open_x = closed_x - cyl_len
    head_x = open_x + cyl_len // 3
    pygame.draw.line(surface, colour, (open_x, y - half_h), (closed_x, y - half_h), 3)
    pygame.draw.line(surface, colour, (open_x, y + half_h), (closed_x, y + half_h), 3)
    pygame.draw.line(surface, colour, (closed_x, y - half_h), (closed_x, y + half_h), 3)
    pygame.draw.line(surface, colour, (closed_x, y), (x1, y), 3)
    pygame.draw.line(surface, colour, (x0, y), (head_x, y), 3)
    pygame.draw.line(surface, colour, (head_x, y - half_h + 4), (head_x, y + half_h - 4), 5)


def render_frame(
    surface: pygame.Surface,
    *,
    x1_m: float,
    x2_m: float,
    settings: object,
    message: str | None = None,
    status: str | None = None,
    message_colour: Colour | None = None,
) -> FrameLayout:
    """Draw one trial frame: the blocks, the spring and damper, feedback and a status line.

    Parameters
    ----------
    surface : pygame.Surface
        Where to draw (the window, or any surface of the settings' size).
    x1_m, x2_m : float
        Positions of block 1 (the handle) and block 2 from their rest positions, m.
    settings : DisplaySettings or any object with the same attributes
    message : str, optional
        Feedback shown large above the blocks (e.g. "Too fast"); a message starting with
        "Good" is drawn in green unless ``message_colour`` says otherwise.
    status : str, optional
        A small line at the bottom left (trial i of n, phase).

    Returns
    -------
    FrameLayout
        Where the blocks were drawn.
    """
    width = int(_get(settings, "width_px"))
    height = int(_get(settings, "height_px"))
    bg = tuple(_get(settings, "background"))
    c1 = tuple(_get(settings, "block1_colour"))
    c2 = tuple(_get(settings, "block2_colour"))
    cs = tuple(_get(settings, "spring_colour"))
    ct = tuple(_get(settings, "text_colour"))
    lay = frame_layout(x1_m, x2_m, settings)
    surface.fill(bg)

    # rail and rest marks: a quiet reference for how far each block has moved
    pygame.draw.line(surface, _RAIL_COLOUR, (0, lay.rail_y + 1), (width, lay.rail_y + 1), 3)
    for rx in (lay.rest1_x, lay.rest2_x):
        pygame.draw.line(surface, _RAIL_COLOUR, (rx, lay.rail_y + 6), (rx, lay.rail_y + 20), 3)

    # spring (upper) and damper (lower) in parallel between the facing sides of the blocks
    left, right = (lay.block1, lay.block2) if lay.block1.centerx <= lay.block2.centerx else (
        lay.block2, lay.block1)  # fmt: skip
    x0, x1 = left.right, right.left
    if x1 - x0 > 16:
        top = left.top + round(left.height * 0.27)
        bottom = left.top + round(left.height * 0.73)
        pygame.draw.line(surface, cs, (x0 + 4, top), (x0 + 4, bottom), 3)
        pygame.draw.line(surface, cs, (x1 - 5, top), (x1 - 5, bottom), 3)
        _spring(surface, cs, x0 + 4, x1 - 5, top)
        _damper(surface, cs, x0 + 4, x1 - 5, bottom)

    for rect, colour in ((lay.block2, c2), (lay.block1, c1)):
        pygame.draw.rect(surface, colour, rect, border_radius=6)
    label = max(18, int(_get(settings, "block_height_px")) // 2)
    _text(surface, "1", label, bg, center=lay.block1.center)
    _text(surface, "2", label, bg, center=lay.block2.center)

    if message:
        colour = message_colour
        if colour is None:
            colour = _GOOD_COLOUR if message.lower().startswith("good") else ct
        _text(surface, message, max(32, height // 11), colour, center=(width // 2, height // 4))
    if status:
        _text(surface, status, max(16, height // 34), _MUTED_COLOUR,
              topleft=(16, height - max(16, height // 34) - 12))  # fmt: skip
    return lay


def render_screen(
    surface: pygame.Surface,
    title: str,
    lines: list[str] | tuple[str, ...] = (),
    *,
    settings: object = None,
) -> None:
    """Draw a between-trial screen: a title and centred lines of text.

    Used for the instructions, "Press SPACE to start the next trial" and the closing screen.
    """
    settings = _DEFAULTS if settings is None else settings
    width, height = surface.get_size()
    surface.fill(tuple(_get(settings, "background")))
    ct = tuple(_get(settings, "text_colour"))
    title_px = max(36, height // 10)
    line_px = max(22, height // 24)
    total = title_px + 30 + len(lines) * int(line_px * 1.4)
    y = max((height - total) // 2, 20)
    _text(surface, title, title_px, ct, center=(width // 2, y + title_px // 2))
    y += title_px + 30
    for line in lines:
        _text(surface, line, line_px, ct, center=(width // 2, y + line_px // 2))
        y += int(line_px * 1.4)


#: Colours of the reaching frame: start circle, target before and after the go cue, cursor.
_START_COLOUR = (120, 120, 126)
_TARGET_COLOUR = (214, 110, 36)
_GO_COLOUR = (28, 128, 64)
_CURSOR_COLOUR = (38, 94, 176)


def reach_to_px(point_m, settings: object) -> tuple[int, int]:
    """A point of the reaching plane (m; the start at the origin, x right, y up) in pixels.

    The origin is the window's centre; far-off points are clamped near the window so a wild
    value draws at its edge instead of failing.
    """
    width = int(_get(settings, "width_px"))
    height = int(_get(settings, "height_px"))
    ppm = float(_get(settings, "pixels_per_m"))
    x, y = (float(v) if v == v else 0.0 for v in point_m)
    px = min(max(width / 2.0 + x * ppm, -width), 2.0 * width)
    py = min(max(height / 2.0 - y * ppm, -height), 2.0 * height)
    return round(px), round(py)


def render_reach_frame(
    surface: pygame.Surface,
    *,
    start_m,
    target_m,
    cursor_m,
    start_radius_m: float,
    target_radius_m: float,
    settings: object,
    go: bool = False,
    message: str | None = None,
    status: str | None = None,
) -> None:
    """Draw one reaching frame: the start circle, the target, the cursor, feedback, status.

    ``target_m`` None hides the target (before its onset); ``go`` draws it in the go colour
    (the go cue).  ``cursor_m`` None hides the cursor.  Sizes are in metres at the display's
    ``pixels_per_m`` (at least 2 px); ``cursor_radius_m`` comes from the settings.
    """
    width = int(_get(settings, "width_px"))
    height = int(_get(settings, "height_px"))
    ppm = float(_get(settings, "pixels_per_m"))
    surface.fill(tuple(_get(settings, "background")))

    def radius(r_m: float) -> int:
        return max(2, round(r_m * ppm))

    pygame.draw.circle(surface, _START_COLOUR, reach_to_px(start_m, settings),
                       radius(start_radius_m), 3)  # fmt: skip
    if target_m is not None:
        colour = _GO_COLOUR if go else _TARGET_COLOUR
        pygame.draw.circle(
            surface, colour, reach_to_px(target_m, settings), radius(target_radius_m)
        )
    if cursor_m is not None:
        r_cursor = float(getattr(settings, "cursor_radius_m", None) or 0.003)
        pygame.draw.circle(
            surface, _CURSOR_COLOUR, reach_to_px(cursor_m, settings), radius(r_cursor)
        )
    ct = tuple(_get(settings, "text_colour"))
    if message:
        colour = _GOOD_COLOUR if message.lower().startswith("good") else ct
        _text(surface, message, max(32, height // 11), colour, center=(width // 2, height // 8))
    if status:
        _text(surface, status, max(16, height // 34), _MUTED_COLOUR,
              topleft=(16, height - max(16, height // 34) - 12))  # fmt: skip


@contextmanager
def _c_stderr_lines():
    """Collect what C libraries write to file descriptor 2 inside the block (a list of lines).

    SDL, and the Wayland and ALSA libraries under it, print straight to the process's stderr
    ("error: XDG_RUNTIME_DIR is invalid or not set in the environment."), past Python's
    ``sys.stderr``; left alone those lines land in the middle of the operator's terminal.
    """
    lines: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no file descriptor 2: nothing to keep apart
        yield lines
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            text = sink.read().decode("utf-8", "replace")
            lines.extend(line.strip() for line in text.splitlines() if line.strip())


def sdl_start_note(lines: list[str], driver: str) -> str | None:
    """The one operator line that stands for SDL's start-up messages (None if there were none)."""
    if not lines:
        return None
    hidden = "; no window can be seen" if driver in ("offscreen", "dummy") else ""
    if any("XDG_RUNTIME_DIR" in line for line in lines):
        return (
            "display: SDL found no Wayland session (XDG_RUNTIME_DIR is not set) and uses "
            f"its '{driver}' driver{hidden}"
        )
    extra = f" (+{len(lines) - 1} more)" if len(lines) > 1 else ""
    return f"display ({driver}{hidden}): SDL said: {lines[0]}{extra}"


class Display:
    """The participant's window.

    Parameters
    ----------
    settings : DisplaySettings or any object with the same attributes
    headless : bool
        Use SDL's dummy video driver (no window; frames can still be saved as PNG).
    title : str
        Window caption.
    """

    def __init__(
        self, settings: object, *, headless: bool = False, title: str = "motorlab"
    ) -> None:
        self.settings = settings
        width = int(_get(settings, "width_px"))
        height = int(_get(settings, "height_px"))
        if width <= 0 or height <= 0:
            raise ProtocolError(f"display: expected a positive window size, found {width}x{height}")
        if headless:
            os.environ["SDL_VIDEODRIVER"] = "dummy"
        try:
            with _c_stderr_lines() as said:
                pygame.display.init()
                pygame.font.init()
                self.surface = pygame.display.set_mode((width, height))
        except pygame.error as exc:
            raise SessionError(
                f"display: cannot open a {width}x{height} window ({exc}); "
                "use headless mode (SDL_VIDEODRIVER=dummy) on a machine without a screen"
            ) from exc
        #: One line about what SDL and the libraries below it printed while the window opened
        #: (None when they printed nothing), for the caller to show the operator.
        self.start_note = sdl_start_note(said, pygame.display.get_driver())
        pygame.display.set_caption(title)
        self.headless = headless
        self._closed = False

    def frame(self, *, x1_m: float, x2_m: float, message=None, status=None) -> FrameLayout:
        """Draw a trial frame and show it."""
        lay = render_frame(self.surface, x1_m=x1_m, x2_m=x2_m, settings=self.settings,
                           message=message, status=status)  # fmt: skip
        pygame.display.flip()
        return lay

    def reach_frame(self, **kwargs) -> None:
        """Draw a reaching frame (:func:`render_reach_frame`'s keywords) and show it."""
        render_reach_frame(self.surface, settings=self.settings, **kwargs)
        pygame.display.flip()

    def screen(self, title: str, lines=()) -> None:
        """Draw a between-trial screen and show it."""
        render_screen(self.surface, title, lines, settings=self.settings)
        pygame.display.flip()

    def poll_keys(self) -> set[str]:
        """Drain the window's events; return the actions pressed since the last call.

        SPACE or RETURN -> ``"next"``, P -> ``"pause"``, ESC or Q -> ``"abort"``; closing the
        window is an abort too.
        """
        actions: set[str] = set()
        for event in pygame.event.get():
            if event.type == pygame.KEYDOWN:
                action = _KEYS.get(event.key)
                if action is not None:
                    actions.add(action)
            elif event.type == pygame.QUIT:
                actions.add(ABORT)
        return actions

    def save_png(self, path) -> None:
        """Save what the window shows now as a PNG."""
        pygame.image.save(self.surface, os.fspath(path))

    def close(self) -> None:
        """Close the window (safe to call twice)."""
        if not self._closed:
            pygame.display.quit()
            self._closed = True

    def __enter__(self) -> Display:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
