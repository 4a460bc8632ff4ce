"""What the tests share: the CLI in a subprocess, a virtual display, and the markers.

Waiting on conditions is ``common.waiting.wait_until`` (the launcher uses it too); a free
loopback port is ``common.waiting.free_port``. Long runs carry ``@pytest.mark.slow``:
``pytest -m "not slow"`` is the quick subset (CONTRIBUTING.md).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from common.waiting import wait_until


class Procs:
    """Child processes of a test (``python ARGS``; ``telerobot`` for ``python -m telerobot
    ARGS``), each logging to ``tmp_path/<name>-<n>.log`` (``p.logname``), all killed at the end."""

    def __init__(self, tmp_path) -> None:
        self.tmp = tmp_path
        self.procs: list[subprocess.Popen] = []

    def start(self, name: str, args: list[str]) -> subprocess.Popen:
        log = open(self.tmp / f"{name}-{len(self.procs)}.log", "wb")
        p = subprocess.Popen([sys.executable, *args], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        p.logname = log.name  # type: ignore[attr-defined]
        self.procs.append(p)
        return p

    def telerobot(self, name: str, args: list[str]) -> subprocess.Popen:
        return self.start(name, ["-m", "telerobot", *args])

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)


@pytest.fixture
def procs(tmp_path):
    """A ``Procs`` for this test: every process it starts is killed when the test ends."""
    ps = Procs(tmp_path)
    yield ps
    ps.close()


@pytest.fixture
def cli():
    """``cli(*args, timeout=300, env=None, cwd=None)``: ``telerobot ARGS`` in a child
    process (``python -m telerobot``), its output captured as text."""

    def run(*args: str, timeout: float = 300, env: dict | None = None, cwd=None) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "telerobot", *args],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=env,
            cwd=cwd,
        )

    return run


def _env_without_display() -> dict:
    env = dict(os.environ)
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


def _display_ready(display: str) -> bool:
    """The view's own test: GLFW initialises on ``display`` (in a child, as the view will).
    A screen grab alone succeeded while GLFW still failed ("no display") on a loaded host."""
    from PIL import ImageGrab

    try:
        ImageGrab.grab(xdisplay=display)
    except OSError:
        return False
    r = subprocess.run(
        [sys.executable, "-c", "from telerobot.viz.view import check_display; check_display()"],
        env=_env_without_display() | {"DISPLAY": display},
        capture_output=True,
        text=True,
        timeout=60,
    )
    return r.returncode == 0


@pytest.fixture(scope="session")
def xvfb():
    """A virtual X display (Xvfb) of 800x600 with a white root window: its name, e.g. ':1'."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb, or ./install.sh): no virtual display for the view")
    from PIL import features

    if not features.check("xcb"):
        pytest.skip("this Pillow has no XCB support: cannot grab the virtual display")
    # -displayfd: Xvfb picks a free display itself and writes its number once it takes
    # clients (no race with another Xvfb started at the same time); -noreset: it does not
    # reset when a test's last client leaves (a view started during a reset cannot connect);
    # -wr: a white root window, so the viewer's window is the non-white part of the screen
    rfd, wfd = os.pipe()
    proc = subprocess.Popen(
        [exe, "-displayfd", str(wfd), "-screen", "0", "800x600x24", "-nolisten", "tcp", "-noreset", "-wr"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        pass_fds=(wfd,),
    )
    os.close(wfd)
    try:
        with os.fdopen(rfd) as f:
            line = f.readline().strip()  # blocks until Xvfb is ready, or '' once it exits
        if not line:
            pytest.skip(f"Xvfb did not start: {proc.stderr.read().decode()[-300:]}")
        n = int(line)
        # the server takes clients now; on a loaded host the view's GLFW init still failed
        # once ("no display"): wait until a client can grab the screen
        wait_until(lambda: _display_ready(f":{n}") or proc.poll() is not None, 20, "Xvfb accepting clients")
        yield f":{n}"
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
