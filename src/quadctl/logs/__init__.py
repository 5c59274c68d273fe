"""Flight logs that practitioners' tools open: MCAP with ROS 2 schemas (Foxglove, PlotJuggler, ``ros2 bag``),
ROS 1 bags (``rosbag``, PlotJuggler) and Parquet/CSV tables (pandas). Topics and columns: ``docs/logs.md``.

* :func:`write` writes one run (a :class:`~quadctl.results.SimResult` and its scenario) in the format its
  suffix names (:data:`FORMATS`); :func:`quadctl.results.load` reads any of them back as a ``SimResult`` (through
  :func:`read`, which gives its parts: this package sits beside ``results`` and does not import it).
* :func:`recording` makes every run flown inside it by :func:`quadctl.experiments.simulate` write its log: to one
  file (``quadctl simulate --log run.mcap``) or one file per run in a directory (``quadctl reproduce --log DIR``);
  :func:`labelled` names the runs flown inside it (an experiment's entry key).
* :func:`check_path` validates a ``--log`` target before any work starts.

Every writer goes through :mod:`quadctl.frames` and writes atomically (temporary file, fsync, rename). The
writers are imported on first use, so importing this package costs nothing.
"""

from __future__ import annotations

import contextvars
import os
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadctl.errors import ConfigError

__all__ = ["FORMATS", "Recording", "check_path", "labelled", "read", "record_run", "recording", "write"]

#: Log formats by file suffix: what each is for.
FORMATS: dict[str, str] = {
    ".mcap": "MCAP with ROS 2 message schemas (Foxglove, PlotJuggler, ros2 bag)",
    ".bag": "ROS 1 bag (rosbag, rqt_bag, PlotJuggler)",
    ".parquet": "Parquet table of the time series (pandas; needs pyarrow)",
    ".csv": "CSV table of the time series (pandas, spreadsheets)",
}


def _writer(suffix: str) -> Callable[[Path, Any], Path]:
    if suffix == ".mcap":
        from quadctl.logs.mcap import write as w
    elif suffix == ".bag":
        from quadctl.logs.bag import write as w
    elif suffix == ".parquet":
        from quadctl.logs.table import write_parquet as w
    else:
        from quadctl.logs.table import write_csv as w
    return w


def _reader(suffix: str) -> Callable[[Path], Any]:
    if suffix == ".mcap":
        from quadctl.logs.mcap import read as r
    elif suffix == ".bag":
        from quadctl.logs.bag import read as r
    elif suffix == ".parquet":
        from quadctl.logs.table import read_parquet as r
    else:
        from quadctl.logs.table import read_csv as r
    return r


def _check_suffix(suffix: str, flag: str, value: object) -> None:
    if suffix not in FORMATS:
        raise ConfigError(flag, str(value), f"must end in one of {', '.join(FORMATS)} (the log format)")
    if suffix == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ConfigError(flag, str(value), "Parquet needs pyarrow: pip install 'quadctl[campaign]'") from None


def _check_writable_dir(d: Path, flag: str, value: object) -> None:
    """``d`` exists or can be created, and a file can be written in it (tried, so read-only mounts are caught)."""
    probe = d
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ConfigError(flag, str(value), f"cannot be written: {probe} is not a directory")
    if probe == d:
        try:
            fd, name = tempfile.mkstemp(dir=d, prefix=".quadctl-log-probe.")
            os.close(fd)
            os.unlink(name)
        except OSError as exc:
            raise ConfigError(flag, str(value), f"cannot be written: {exc.strerror or exc}") from None
    elif not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(flag, str(value), f"cannot be written: no write permission in {probe}")


def check_path(path: str | os.PathLike[str], flag: str = "--log", directory: bool = False, suffix: str = "") -> Path:
    """Validate a log target before any work: a file whose suffix is in :data:`FORMATS` (or, with ``directory``,
    a directory for files of ``suffix``) in a place that can be written. Raises :class:`ConfigError` naming
    ``flag``."""
    p = Path(path)
    if directory:
        _check_suffix(suffix, f"{flag}-format", suffix.lstrip("."))
        if p.exists() and not p.is_dir():
            raise ConfigError(flag, str(path), "must be a directory (one log per run is written into it)")
        _check_writable_dir(p, flag, path)
        return p
    if p.is_dir():
        raise ConfigError(flag, str(path), "is a directory; give a file name such as run.mcap")
    _check_suffix(p.suffix.lower(), flag, path)
    _check_writable_dir(p.parent if str(p.parent) else Path("."), flag, path)
    return p


def write(
    path: str | os.PathLike[str],
    result: Any,
    scenario: Any,
    *,
    label: str | None = None,
    overrides: dict[str, Any] | None = None,
) -> Path:
    """Write the flight log of ``result`` (a :class:`~quadctl.results.SimResult`) flown on ``scenario`` (its
    :class:`~quadctl.scenarios.Scenario`) in the format of the path's suffix; returns the path written."""
    from quadctl.logs.flight import Flight

    p = Path(path)
    _check_suffix(p.suffix.lower(), "log path", path)
    return _writer(p.suffix.lower())(p, Flight.of(result, scenario, label=label, overrides=overrides))


def read(path: str | os.PathLike[str]) -> Any:
    """(metadata, time series, internals) of a flight log written by :func:`write` (any suffix of :data:`FORMATS`);
    :func:`quadctl.results.load` makes the ``SimResult`` of them."""
    p = Path(path)
    _check_suffix(p.suffix.lower(), "log file", path)
    if not p.is_file():
        raise ConfigError("log file", str(path), "file not found")
    return _reader(p.suffix.lower())(p)


# --------------------------------------------------------------------------------------------------------------
# Recording the runs of a command
# --------------------------------------------------------------------------------------------------------------


@dataclass
class Recording:
    """Where the runs flown inside :func:`recording` write their logs, and what was written.

    ``file``: the one log of a single run; ``directory`` + ``suffix``: ``<directory>/<scenario>-<label>.<suffix>``
    per run (``-2``, ``-3``, ... when the same scenario and label are flown again, e.g. with other sensors).
    """

    file: Path | None = None
    directory: Path | None = None
    suffix: str = ".mcap"
    written: list[Path] = field(default_factory=list)

    def target(self, scenario: str, label: str) -> Path:
        if self.file is not None:
            if self.written:
                raise ConfigError("--log", str(self.file), "takes one run; use a directory for several")
            return self.file
        assert self.directory is not None
        stem, k = f"{scenario}-{label}", 2
        path = self.directory / f"{stem}{self.suffix}"
        while path in self.written:
            path, k = self.directory / f"{stem}-{k}{self.suffix}", k + 1
        return path


_RECORDING: contextvars.ContextVar[Recording | None] = contextvars.ContextVar("quadctl_log_recording", default=None)
_LABEL: contextvars.ContextVar[str | None] = contextvars.ContextVar("quadctl_log_label", default=None)
_NAMING = threading.Lock()


@contextmanager
def recording(
    file: str | os.PathLike[str] | None = None,
    directory: str | os.PathLike[str] | None = None,
    suffix: str = ".mcap",
) -> Iterator[Recording]:
    """Within the block, every run of :func:`quadctl.experiments.simulate` writes its flight log: to ``file``
    (one run), or into ``directory`` as ``<scenario>-<label><suffix>``. Yields the :class:`Recording`, whose
    ``written`` lists the files."""
    if (file is None) == (directory is None):
        raise ValueError("recording() takes a file or a directory")
    rec = Recording(
        file=Path(file) if file is not None else None,
        directory=Path(directory) if directory is not None else None,
        suffix=suffix if suffix.startswith(".") else f".{suffix}",
    )
    token = _RECORDING.set(rec)
    try:
        yield rec
    finally:
        _RECORDING.reset(token)


@contextmanager
def labelled(label: str) -> Iterator[None]:
    """Runs flown inside the block are logged under ``label`` (default: their controller's name)."""
    token = _LABEL.set(label)
    try:
        yield
    finally:
        _LABEL.reset(token)


def record_run(result: Any, scenario: Any, overrides: dict[str, Any] | None = None) -> Path | None:
    """Write ``result``'s log if a :func:`recording` is active (called by :func:`quadctl.experiments.simulate`);
    returns the path written, or None."""
    rec = _RECORDING.get()
    if rec is None:
        return None
    label = _LABEL.get() or result.controller
    with _NAMING:  # runs flown side by side (experiments.common.side_by_side) take their file names one at a time
        path = rec.target(result.scenario, label)
        rec.written.append(path)
    return write(path, result, scenario, label=label, overrides=overrides)
