"""Projector back-ends: what shows a layer's mask for its exposure, then blanks.

- ``record:DIR`` shows nothing: every frame it would show is written as ``DIR/NNNNN.png`` (the
  exact PNG of the job) and every exposure appended to ``DIR/exposures.jsonl`` as
  ``{"layer", "file", "on", "off"}`` with ``time.monotonic()`` times (CONTRACT); an exposure cut
  short by Ctrl-C or an error also carries ``"aborted": true``.
- ``window[:DISPLAY]``: a full-screen pygame window on display DISPLAY (default 0), black between
  exposures. Headless runs use ``SDL_VIDEODRIVER=dummy``.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Protocol

from shrinkfold.errors import ShrinkfoldError, atomic_write_bytes


class Projector(Protocol):
    def show(self, layer: int, png: bytes) -> float:
        """Show a layer's mask; return the monotonic time it went on."""
        ...

    def blank(self, aborted: bool = False) -> float:
        """Show black; return the monotonic time the mask went off (no-op when blank)."""
        ...

    def wait(self, seconds: float) -> None:
        """Keep showing for ``seconds`` (a window keeps its event loop alive)."""
        ...

    def close(self) -> None: ...


class RecordProjector:
    """Write frames and exposure times into a folder instead of showing them."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._log = open(self.folder / "exposures.jsonl", "a", encoding="utf-8")  # noqa: SIM115
        except OSError as exc:
            raise ShrinkfoldError(f"--projector record:{folder}: {exc.strerror}") from None
        self._on: tuple[int, str, float] | None = None

    def show(self, layer: int, png: bytes) -> float:
        name = f"{layer:05d}.png"
        atomic_write_bytes(self.folder / name, png)
        on = time.monotonic()
        self._on = (layer, name, on)
        return on

    def blank(self, aborted: bool = False) -> float:
        off = time.monotonic()
        if self._on is None:
            return off
        layer, name, on = self._on
        self._on = None
        entry: dict[str, Any] = {"layer": layer, "file": name, "on": on, "off": off}
        if aborted:
            entry["aborted"] = True
        self._log.write(json.dumps(entry) + "\n")
        self._log.flush()
        os.fsync(self._log.fileno())
        return off

    def wait(self, seconds: float) -> None:
        time.sleep(max(0.0, seconds))

    def close(self) -> None:
        self.blank(aborted=True)
        self._log.close()


class _Chatter:
    """What SDL wrote to the process's stderr while it probed its video drivers."""

    def __init__(self) -> None:
        self.text = ""

    def forward(self) -> None:
        if self.text:
            sys.stderr.write(self.text)
            sys.stderr.flush()


@contextlib.contextmanager
def _sdl_chatter() -> Iterator[_Chatter]:
    """Hold file descriptor 2 while SDL probes its drivers: on a machine without a display it
    writes its own lines there (a Wayland probe's "XDG_RUNTIME_DIR is invalid or not set"),
    which would stand before the one error line this projector then gives."""
    chatter = _Chatter()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            yield chatter
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            held.seek(0)
            chatter.text = held.read().decode("utf-8", "replace")


class WindowProjector:
    """A full-screen pygame window; the mask must match the display's size."""

    def __init__(self, display: int, size: tuple[int, int]) -> None:
        chosen = os.environ.get("SDL_VIDEODRIVER")
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame

        self._pg = pygame
        with _sdl_chatter() as chatter:
            pygame.display.init()
        driver = pygame.display.get_driver()
        if driver not in ("offscreen", "dummy") or driver == chosen:
            chatter.forward()  # a display: what SDL said about it may matter
        if driver in ("offscreen", "dummy") and driver != chosen:
            # where SDL finds no display it falls back to a driver that shows nothing: the job
            # would be "exposed" into it
            pygame.display.quit()
            raise ShrinkfoldError(
                f"--projector window:{display}: SDL found no display, only its '{driver}' "
                f"driver, which shows nothing (is DISPLAY set? --projector record:DIR writes "
                f"the frames instead)"
            )
        count = pygame.display.get_num_displays()
        if not 0 <= display < count:
            pygame.display.quit()
            raise ShrinkfoldError(
                f"--projector window:{display}: no such display ({count} found: 0-{count - 1})"
            )
        # SDL's headless "dummy" driver has no video modes: a plain surface of the mask size.
        headless = pygame.display.get_driver() == "dummy"
        flags = 0 if headless else pygame.FULLSCREEN | pygame.NOFRAME
        self.screen = pygame.display.set_mode(size, flags, display=display)
        if self.screen.get_size() != size:
            got = self.screen.get_size()
            pygame.display.quit()
            raise ShrinkfoldError(
                f"--projector window:{display}: the display is {got[0]} x {got[1]} px, the job's "
                f"masks {size[0]} x {size[1]} px"
            )
        pygame.mouse.set_visible(False)
        self.size = size
        self._shown = False
        self.frames = 0
        self.blank()

    def _pump(self) -> None:
        self._pg.event.pump()

    def show(self, layer: int, png: bytes) -> float:
        import io

        image = self._pg.image.load(io.BytesIO(png), f"{layer:05d}.png")
        if image.get_size() != self.size:
            raise ShrinkfoldError(f"layer {layer}: mask size {image.get_size()} != {self.size}")
        self.screen.blit(image, (0, 0))
        self._pg.display.flip()
        self._shown = True
        self.frames += 1
        return time.monotonic()

    def blank(self, aborted: bool = False) -> float:
        self.screen.fill((0, 0, 0))
        self._pg.display.flip()
        self._shown = False
        return time.monotonic()

    def wait(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self._pump()
            time.sleep(min(left, 0.02))

    def close(self) -> None:
        self.blank()
        self._pg.display.quit()


def open_projector(spec: str, size: tuple[int, int]) -> Projector:
    """``record:DIR`` or ``window[:DISPLAY]`` -> a projector for masks of ``size`` (columns, rows).

    Raises:
        ShrinkfoldError: an unknown spec or an unusable display.
    """
    kind, _, arg = spec.partition(":")
    if kind == "record":
        if not arg:
            raise ShrinkfoldError("--projector record:DIR needs a folder")
        return RecordProjector(Path(arg))
    if kind == "window":
        try:
            display = int(arg) if arg else 0
        except ValueError:
            raise ShrinkfoldError(f"--projector {spec}: DISPLAY must be a number") from None
        try:
            return WindowProjector(display, size)
        except ImportError:
            raise ShrinkfoldError("--projector window needs pygame (pip install pygame)") from None
        except Exception as exc:
            if isinstance(exc, ShrinkfoldError):
                raise
            raise ShrinkfoldError(f"--projector {spec}: cannot open the display ({exc})") from None
    raise ShrinkfoldError(f"--projector {spec}: expected window[:DISPLAY] or record:DIR")
