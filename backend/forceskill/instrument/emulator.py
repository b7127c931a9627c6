"""Build and run the scalpel emulator ``scalpel-emu``: the firmware core on a pseudo-terminal.

The emulator is the firmware's portable core on Linux behind a pseudo-terminal; the server
reads it with pyserial exactly as it reads the real device. Its C sources ship inside the
wheel (``forceskill/_firmware``) and sit at ``firmware/`` in a source checkout. A checkout
builds with ``make -C firmware emulator`` into ``firmware/build/``; an installed package
builds on first use into the per-user cache (``$XDG_CACHE_HOME/forceskill`` or
``~/.cache/forceskill``), in a folder named after a hash of the sources so that an upgrade
rebuilds. The emulator runs as a subprocess whose first stdout line is the path to open.
"""

from __future__ import annotations

import hashlib
import logging
import os
import queue
import shutil
import subprocess
import tempfile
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
    "cache_dir",
    "emulator_binary",
    "firmware_dir",
    "run_emulator",
    "sources_digest",
]

logger = logging.getLogger(__name__)

_BINARY_NAME = "scalpel-emu"
_PACKAGE = Path(__file__).resolve().parents[1]
_CHECKOUT_FIRMWARE = _PACKAGE.parents[1] / "firmware"
# What the emulator is built from (the Makefile's emulator target): hashed for the cache key.
_EMULATOR_SOURCES = ("Makefile", "src/core/*.c", "src/core/*.h", "host/*.c", "host/*.h")
_INSTALL_HINT = "install them (Debian/Ubuntu: sudo apt-get install gcc make) and try again"


class EmulatorError(RuntimeError):
    """The emulator could not be found, built or started."""


class EmulatorBuildError(EmulatorError):
    """The build tools are missing or the build failed; the message says which."""


MAX_SPEED = 20.0
"""The fastest ``speed`` scalpel-emu accepts (times real time)."""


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
    ``lossless`` makes the emulator wait for a slow reader instead of dropping samples, for
    tests of what is read whatever the machine's load (the device itself drops).
    ``wait_for_tare`` streams rest until the host's first tare command, then the script, as a
    trainee waits for the zero before cutting (the server's emulator sessions use it).
    ``speed`` streams that many times faster than real time (1-20): the same samples and
    device times, sooner, so that a demo or a test records a whole trial in seconds.
    """

    protocol: Literal["framed", "text"] = "framed"
    rate_hz: int = 30
    script: Path | None = None
    trial: str | None = None
    force_scale: float = 1.0
    script_rate_hz: float = 30.0
    incisions: int = 12
    pause_s: float = 2.0
    speed: float = 1.0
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
    lossless: bool = False
    wait_for_tare: bool = False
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
        if not 1.0 <= self.speed <= MAX_SPEED:
            raise EmulatorOptionsError(f"speed must be 1-{MAX_SPEED:g}, got {self.speed}")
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
            f"--speed={self.speed!r}",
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
        if self.lossless:
            args.append("--lossless")
        if self.wait_for_tare:
            args.append("--wait-for-tare")
        return [*args, *self.extra_args]


def firmware_dir() -> Path:
    """The firmware sources: inside the wheel (``_firmware``) or the checkout's ``firmware/``.

    Raises
    ------
    EmulatorError
        If neither is present (a wheel built without them).
    """
    for candidate in (_PACKAGE / "_firmware", _CHECKOUT_FIRMWARE):
        if (candidate / "Makefile").is_file():
            return candidate
    raise EmulatorError(
        f"firmware sources not found in {_PACKAGE / '_firmware'} or {_CHECKOUT_FIRMWARE}"
    )


def cache_dir() -> Path:
    """The per-user cache folder (``$XDG_CACHE_HOME/forceskill`` or ``~/.cache/forceskill``)."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if os.path.isabs(xdg) else Path.home() / ".cache"
    return base / "forceskill"


def sources_digest(firmware: Path) -> str:
    """SHA-256 (first 16 hex digits) of the files the emulator is built from, with their names."""
    digest = hashlib.sha256()
    files = sorted({path for pattern in _EMULATOR_SOURCES for path in firmware.glob(pattern)})
    for path in files:
        digest.update(path.relative_to(firmware).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def emulator_binary(firmware: Path | None = None) -> Path:
    """Where ``scalpel-emu`` is (or will be) built for these sources.

    ``firmware/build/`` in a source checkout; otherwise the per-user cache, in a folder keyed
    by :func:`sources_digest` (the installed sources are never written to).
    """
    firmware = firmware or firmware_dir()
    if firmware.resolve() == _CHECKOUT_FIRMWARE.resolve():
        return firmware / "build" / _BINARY_NAME
    return cache_dir() / f"{_BINARY_NAME}-{sources_digest(firmware)}" / _BINARY_NAME


def _build_tools() -> tuple[str, str]:
    """``make`` and the C compiler (``$CC``, else cc, else gcc), or a message naming the missing."""
    make = shutil.which("make")
    wanted = os.environ.get("CC", "").split()
    names = wanted[:1] or ["cc", "gcc"]
    compiler = next((found for name in names if (found := shutil.which(name))), None)
    missing = [
        *([] if compiler else [" or ".join(names) + " (a C compiler)"]),
        *([] if make else ["make"]),
    ]
    if missing:
        raise EmulatorBuildError(
            "the emulated scalpel is compiled from the firmware sources on first use, but "
            f"{' and '.join(missing)} {'is' if len(missing) == 1 else 'are'} not installed; "
            + _INSTALL_HINT
        )
    return make, " ".join([compiler, *wanted[1:]])  # type: ignore[list-item]


def build_emulator(firmware: Path | None = None) -> Path:
    """Build ``scalpel-emu`` if needed with the firmware's Makefile; return the binary's path.

    A checkout runs ``make -C firmware emulator`` (incremental). An installed package builds
    once per source hash into a fresh folder of the cache and moves the finished binary into
    place, so a build cut short or two servers building at once never leave a broken binary.

    Raises
    ------
    EmulatorBuildError
        If make or the C compiler is missing, or the build fails.
    """
    firmware = firmware or firmware_dir()
    binary = emulator_binary(firmware)
    in_checkout = binary.parent == firmware / "build"
    if not in_checkout and os.access(binary, os.X_OK):
        return binary
    make, compiler = _build_tools()
    if in_checkout:
        _make(make, firmware, compiler, None)
        return binary
    binary.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="build-", dir=binary.parent) as scratch:
        _make(make, firmware, compiler, Path(scratch))
        os.replace(Path(scratch) / _BINARY_NAME, binary)
    logger.info("built %s from %s", binary, firmware)
    return binary


def _make(make: str, firmware: Path, compiler: str, build_dir: Path | None) -> None:
    command = [make, "-C", str(firmware), f"CC={compiler}", "emulator"]
    if build_dir is not None:
        command.insert(-1, f"BUILD={build_dir}")
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, check=False)
    if result.returncode != 0:
        raise EmulatorBuildError(f"building scalpel-emu failed:\n{result.stdout}{result.stderr}")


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
        Build first when needed (a no-op when the binary is up to date).
    startup_timeout : float
        Seconds to wait for the first stdout line (the pty path).
    """
    options = options or EmulatorOptions()
    binary = build_emulator() if build else emulator_binary()
    if not os.access(binary, os.X_OK):
        raise EmulatorError(f"{binary} is missing; build it with build_emulator()")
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
