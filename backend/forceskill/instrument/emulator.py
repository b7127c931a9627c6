"""Run the scalpel emulator (``firmware/build/scalpel-emu``) from a source checkout.

The emulator is the firmware's portable core on Linux behind a pseudo-terminal; the server
reads it with pyserial exactly as it reads the real device. This module finds ``firmware/``
next to the package, builds the emulator with ``make`` when needed and runs it as a
subprocess whose first stdout line is the path to open.
"""

from __future__ import annotations

import logging
import os
import queue
import shutil
import subprocess
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

__all__ = [
    "EmulatorBuildError",
    "EmulatorError",
    "EmulatorOptions",
    "EmulatorOptionsError",
    "RunningEmulator",
    "build_emulator",
    "firmware_dir",
    "run_emulator",
]

logger = logging.getLogger(__name__)

_BINARY = Path("build") / "scalpel-emu"


class EmulatorError(RuntimeError):
    """The emulator could not be found, built or started."""


class EmulatorBuildError(EmulatorError):
    """``make -C firmware emulator`` failed; the message holds make's output."""


class EmulatorOptionsError(ValueError):
    """An emulator option is out of range."""


@dataclass(frozen=True, slots=True)
class EmulatorOptions:
    """Command-line options of ``scalpel-emu`` (see ``scalpel-emu --help``).

    ``script`` is a CSV with columns incision, sample, force (newtons; optional ``trial``
    column filtered by ``trial``); without it a synthetic trial of ``incisions`` incisions is
    streamed. Fault injection: ``garbage_rate`` and ``corrupt_rate`` are per-sample
    probabilities; ``close_after`` closes the pty once after that many streamed samples and
    reopens it ``reopen_ms`` later (at ``link`` if given, else at a new path it prints).
    """

    protocol: Literal["framed", "text"] = "framed"
    rate_hz: int = 30
    script: Path | None = None
    trial: str | None = None
    force_scale: float = 1.0
    script_rate_hz: float = 30.0
    incisions: int = 12
    pause_s: float = 2.0
    counts_per_newton: float = 3752.0
    noise_counts: float = 8.0
    drift_counts_per_s: float = 1.0
    common_drift_counts: float = 500.0
    seed: int = 1
    serial_number: str = "EMU-0001"
    link: Path | None = None
    garbage_rate: float = 0.0
    corrupt_rate: float = 0.0
    close_after: int = 0
    reopen_ms: int = 500
    extra_args: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.protocol not in ("framed", "text"):
            raise EmulatorOptionsError(
                f"protocol must be 'framed' or 'text', not {self.protocol!r}"
            )
        if not 1 <= self.rate_hz <= 2000:
            raise EmulatorOptionsError(f"rate_hz must be 1-2000, got {self.rate_hz}")
        for name in ("garbage_rate", "corrupt_rate"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise EmulatorOptionsError(f"{name} must be a probability in [0, 1]")
        if self.counts_per_newton <= 0 or self.script_rate_hz <= 0:
            raise EmulatorOptionsError("counts_per_newton and script_rate_hz must be positive")
        if self.pause_s < 0 or self.noise_counts < 0 or self.close_after < 0:
            raise EmulatorOptionsError("pause_s, noise_counts and close_after must be >= 0")
        if self.script is not None and not Path(self.script).is_file():
            raise EmulatorOptionsError(f"force script {self.script} does not exist")
        if len(self.serial_number) > 24 or not self.serial_number.isascii():
            raise EmulatorOptionsError("serial_number must be at most 24 ASCII characters")

    def to_args(self) -> list[str]:
        """The options as ``scalpel-emu`` arguments."""
        args = [
            f"--protocol={self.protocol}",
            f"--rate={self.rate_hz}",
            f"--force-scale={self.force_scale!r}",
            f"--script-rate={self.script_rate_hz!r}",
            f"--incisions={self.incisions}",
            f"--pause={self.pause_s!r}",
            f"--counts-per-newton={self.counts_per_newton!r}",
            f"--noise={self.noise_counts!r}",
            f"--drift={self.drift_counts_per_s!r}",
            f"--common-drift={self.common_drift_counts!r}",
            f"--seed={self.seed}",
            f"--serial={self.serial_number}",
            f"--garbage-rate={self.garbage_rate!r}",
            f"--corrupt-rate={self.corrupt_rate!r}",
            f"--close-after={self.close_after}",
            f"--reopen-ms={self.reopen_ms}",
        ]
        if self.script is not None:
            args.append(f"--script={self.script}")
        if self.trial is not None:
            args.append(f"--trial={self.trial}")
        if self.link is not None:
            args.append(f"--link={self.link}")
        return [*args, *self.extra_args]


def firmware_dir() -> Path:
    """``firmware/`` of the source checkout this package runs from.

    Raises
    ------
    EmulatorError
        If the package is not running from a checkout (e.g. an installed wheel).
    """
    candidate = Path(__file__).resolve().parents[3] / "firmware"
    if not (candidate / "Makefile").is_file():
        raise EmulatorError(
            f"firmware sources not found at {candidate}; the emulator needs a source checkout"
        )
    return candidate


def build_emulator(firmware: Path | None = None) -> Path:
    """Run ``make -C firmware emulator`` (incremental) and return the binary's path.

    Raises
    ------
    EmulatorBuildError
        If make is missing or the build fails.
    """
    firmware = firmware or firmware_dir()
    make = shutil.which("make")
    if make is None:
        raise EmulatorBuildError("'make' is not installed; it is needed to build scalpel-emu")
    result = subprocess.run(
        [make, "-C", str(firmware), "emulator"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    if result.returncode != 0:
        raise EmulatorBuildError(f"building scalpel-emu failed:\n{result.stdout}{result.stderr}")
    return firmware / _BINARY


class RunningEmulator:
    """A started emulator: its pty ``path``, the ``process`` and its later stdout events."""

    def __init__(self, process: subprocess.Popen[str], path: str) -> None:
        self.process = process
        self.path = path
        self._events: queue.Queue[str] = queue.Queue()
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self._events.put(line.rstrip("\n"))

    def wait_for_event(self, prefix: str, timeout: float) -> str:
        """Wait for a stdout line starting with ``prefix`` (``"reopened"``, ``"script-end"``).

        Returns the rest of the line; raises :class:`EmulatorError` on timeout.
        """
        try:
            while True:
                line = self._events.get(timeout=timeout)
                if line.startswith(prefix):
                    return line[len(prefix) :].strip()
        except queue.Empty:
            raise EmulatorError(f"emulator printed no {prefix!r} line within {timeout} s") from None

    def join_output(self, timeout: float) -> None:
        """Wait for the stdout reader to see end of file (after the process ended)."""
        self._reader.join(timeout)

    def stop(self, timeout: float = 5.0) -> int:
        """Terminate the emulator (SIGTERM, then SIGKILL); returns its exit code."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=timeout)
        return self.process.returncode


@contextmanager
def run_emulator(
    options: EmulatorOptions | None = None,
    *,
    build: bool = True,
    startup_timeout: float = 10.0,
) -> Iterator[RunningEmulator]:
    """Start ``scalpel-emu`` and yield it once its pty exists; stop it on exit.

    Parameters
    ----------
    options : EmulatorOptions, optional
        Emulator settings; defaults to a synthetic 12-incision trial at 30 Hz, framed.
    build : bool
        Run make first (a no-op when the binary is up to date).
    startup_timeout : float
        Seconds to wait for the first stdout line (the pty path).
    """
    options = options or EmulatorOptions()
    binary = build_emulator() if build else firmware_dir() / _BINARY
    if not os.access(binary, os.X_OK):
        raise EmulatorError(f"{binary} is missing; run `make -C firmware emulator`")
    process = subprocess.Popen(
        [str(binary), *options.to_args()], stdout=subprocess.PIPE, text=True, bufsize=1
    )
    emulator: RunningEmulator | None = None
    try:
        path = _first_line(process, startup_timeout)
        emulator = RunningEmulator(process, path)
        logger.info("scalpel emulator on %s (pid %d)", path, process.pid)
        yield emulator
    finally:
        if emulator is not None:
            emulator.stop()
            emulator.join_output(timeout=2.0)
        elif process.poll() is None:
            process.kill()
            process.wait(timeout=5)
        if process.stdout is not None:
            process.stdout.close()


def _first_line(process: subprocess.Popen[str], timeout: float) -> str:
    assert process.stdout is not None
    box: list[str] = []
    reader = threading.Thread(target=lambda: box.append(process.stdout.readline()), daemon=True)
    reader.start()
    reader.join(timeout)
    if not box or not box[0].strip():
        process.kill()
        process.wait(timeout=5)
        raise EmulatorError(
            f"scalpel-emu did not print its pty path within {timeout} s "
            f"(exit code {process.returncode})"
        )
    return box[0].strip()
