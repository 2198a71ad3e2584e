"""Run logs: record every CAN frame of a run, and read logs back robustly.

A run log is a CAN log file written by python-can's own writers (the format is chosen by
the suffix through :func:`can.Logger`: ``.blf``, ``.asc``, ``.log`` (candump ``-L``),
``.mf4`` where python-can's ``mf4`` extra is installed, ``.trc``, ``.csv``, and ``.gz``
text variants), plus a JSON *sidecar* next to it, ``PATH + ".json"`` (``run.blf.json``),
holding what is needed to reproduce the run: the caller's metadata (configuration, seed,
controller, ...), package versions and the SHA-256 of the DBC file.

Crash policy
------------
A partial but readable log is worth more than nothing after a crash, so frames are written
straight to the final file name (no temp-and-rename) and flushed to the OS with the first
frame logged ``flush_interval`` seconds or more after the previous flush (BLF in small
containers, so little is held in memory). The
sidecar, in contrast, is always replaced atomically (temp file + :func:`os.replace`): it is
written with ``"complete": false`` when the log opens and rewritten with
``"complete": true`` and the frame counts on :meth:`RunLog.close`. A log whose sidecar says
``complete: false`` comes from a run that did not close its log; :func:`read_log` reads
what is there and reports the log as incomplete.

Reading
-------
:func:`read_log` reads the whole file with python-can's readers and checks it: a truncated
or corrupt file raises :class:`LogError` naming the file and where it broke (line number for
text formats, byte offset for BLF, frame index otherwise), unless ``partial=True``, which
keeps the frames before the break. Logs from ``candump -L`` and from python-can's
``can.logger`` read the same way (they have no sidecar).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import gzip
import hashlib
import json
import math
import os
import platform
import stat
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from datetime import UTC, datetime
from importlib import metadata as importlib_metadata
from pathlib import Path
from types import TracebackType
from typing import IO, Any, cast

import can
import can.io.blf
import can.io.player

from hilbridge.errors import HilbridgeError
from hilbridge.jsonable import jsonable

__all__ = [
    "SIDECAR_SCHEMA",
    "UPGRADE_NOTES",
    "SidecarCheck",
    "LogContents",
    "LogError",
    "RunLog",
    "check_sidecar",
    "DIGEST_HEAD_FRAMES",
    "FrameDigest",
    "dbc_sha256",
    "load_sidecar",
    "log_suffix",
    "package_versions",
    "read_log",
    "read_sidecar",
    "sidecar_path",
]

#: Schema tag and version of the sidecar JSON.
SIDECAR_SCHEMA = "hilbridge-runlog/1"

#: Packages whose versions go into the sidecar.
_PACKAGES = ("hilbridge", "python-can", "cantools", "numpy", "scipy", "filterpy")

#: Suffixes whose files are text, read line by line (line numbers in errors).
_TEXT_SUFFIXES = (".asc", ".log", ".trc", ".csv")


class LogError(HilbridgeError, ValueError):
    """A log (or its sidecar) cannot be written or read.

    ``str(err)`` reads ``"PATH: WHERE: what went wrong"``; ``where`` is e.g. ``"line 12"``,
    ``"byte offset 4096"`` or ``"frame 31"`` (empty when it concerns the whole file).
    ``partial_helps`` is True when frames were read before the break, i.e. when reading
    with ``partial=True`` would keep some (not for an empty file, random bytes, a format
    whose reader is not installed or a bad sidecar).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        where: str,
        message: str,
        *,
        partial_helps: bool = False,
    ) -> None:
        self.path = Path(path)
        self.where = where
        self.message = message
        self.partial_helps = partial_helps
        super().__init__(f"{self.path}: {where}: {message}" if where else f"{path}: {message}")


def sidecar_path(path: str | os.PathLike[str]) -> Path:
    """Return the sidecar of a log: the log's path with ``.json`` appended."""
    p = Path(path)
    return p.with_name(p.name + ".json")


def log_suffix(path: str | os.PathLike[str]) -> str:
    """Return a log's format suffix, lower case, ``.gz`` dropped (``x.asc.gz`` -> ``.asc``)."""
    suffixes = [s.lower() for s in Path(path).suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    return suffixes[-1] if suffixes else ""


#: Frames hashed into the sidecar's ``head_sha256`` (checks a truncated log's beginning).
DIGEST_HEAD_FRAMES = 256


class FrameDigest:
    """SHA-256 of a log's frames (ID, standard/extended, payload; error frames left out).

    Timestamps, channel and direction are not hashed, so a ``candump`` capture of a
    replay hashes like the log replayed; every log format python-can writes keeps what is
    hashed. The first :data:`DIGEST_HEAD_FRAMES` frames are also hashed on their own
    (``head``), so the beginning of a truncated log can still be checked.
    """

    def __init__(self) -> None:
        self._all = hashlib.sha256()
        self._head: str | None = None
        self.count = 0

    def update(self, msg: can.Message) -> None:
        """Hash one frame (error frames are skipped)."""
        if msg.is_error_frame:
            return
        data = bytes(msg.data or b"")
        flags = 1 if msg.is_extended_id else 0
        self._all.update(
            msg.arbitration_id.to_bytes(4, "little") + bytes((flags, len(data))) + data
        )
        self.count += 1
        if self.count == DIGEST_HEAD_FRAMES:
            self._head = self._all.hexdigest()

    @property
    def hexdigest(self) -> str:
        """Digest of every frame hashed so far."""
        return self._all.hexdigest()

    @property
    def head(self) -> str | None:
        """Digest of the first :data:`DIGEST_HEAD_FRAMES` frames (None with fewer)."""
        return self._head

    @classmethod
    def of(cls, messages: list[can.Message]) -> FrameDigest:
        """The digest of a list of frames."""
        digest = cls()
        for msg in messages:
            digest.update(msg)
        return digest


def dbc_sha256(path: str | os.PathLike[str]) -> str:
    """Return the hex SHA-256 of a DBC file's bytes (what the sidecar records)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def package_versions() -> dict[str, str | None]:
    """Return the installed versions of the packages a run depends on (None if absent)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _write_json_atomic(path: Path, data: dict[str, Any], mode: int = 0o644) -> None:
    """Write ``data`` to ``path`` so that a reader sees the old or the new file, never half.

    ``mode`` is the file's permission bits (a temp file is created 0600).
    """
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=2, sort_keys=False, allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class RunLog:
    """Record every frame of a run to a CAN log file plus its JSON sidecar.

    Call the instance with each :class:`can.Message` sent or received (it is a listener,
    see ``Endpoint(bus, codec, listeners=[...])``); it is thread-safe, so the two nodes of
    one process may share it. Use it as a context manager or call :meth:`close`.

    Parameters
    ----------
    path : str or os.PathLike
        Log file; the suffix picks python-can's writer (``.blf``, ``.asc``, ``.log``,
        ``.mf4``, ``.trc``, ``.csv``, ``.asc.gz``, ...). Parent directories must exist.
    metadata : dict
        What the run was: configuration (dataclasses are converted), seed, controller,
        command line, ... Stored under ``"run"`` in the sidecar. A key ``"dbc_path"``
        (the codec's DBC file) makes the sidecar record the DBC's SHA-256.
    dbc_path : str or os.PathLike, optional
        The DBC file, if not given in ``metadata``.
    clock : callable, optional
        Time source (s) for every frame's timestamp, e.g. the simulated time of a lockstep
        run. Without it a frame keeps its own timestamp (set by the bus on reception) and
        a frame without one (0.0, e.g. just built for sending) gets :func:`time.time`.
    flush_interval : float
        Time (s) after a flush from which the next frame logged flushes the buffers to the
        OS again (a quiet bus flushes nothing until its next frame or :meth:`close`).

    Notes
    -----
    Direction: a frame passed with ``tx=True`` (or built with ``is_rx=False``) is logged
    as transmitted (``Tx`` in ASC, ``T`` in candump format, the DIR flag in BLF). The caller's
    message object is never modified (a copy is logged when timestamp or direction change).

    A write error (disk full, ...) does not raise in the caller's thread: logging stops,
    the error is kept in :attr:`error` and in the sidecar, and :meth:`close` raises
    :class:`LogError`. A single frame the writer cannot represent is counted in
    :attr:`unlogged` (and the sidecar) and logging goes on.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: dict[str, Any],
        *,
        dbc_path: str | os.PathLike[str] | None = None,
        clock: Callable[[], float] | None = None,
        flush_interval: float = 1.0,
    ) -> None:
        self.path = Path(path)
        self.sidecar = sidecar_path(self.path)
        self._clock = clock
        self._flush_interval = float(flush_interval)
        self._lock = threading.Lock()
        self._closed = False
        self.error: str | None = None
        self.unlogged = 0  # frames the writer refused (counted, the log goes on)
        self.unlogged_error: str | None = None
        self.frames = 0
        self.tx = 0
        self.rx = 0
        self._ids: Counter[str] = Counter()
        self._digest = FrameDigest()
        self._first_t: float | None = None
        self._last_t: float | None = None
        self._last_flush = time.monotonic()

        suffix = log_suffix(self.path)
        if suffix == ".mf4" and not _have_asammdf():
            raise LogError(
                self.path, "", "writing .mf4 needs python-can's mf4 extra (pip install asammdf)"
            )
        meta = dict(metadata)
        dbc = dbc_path if dbc_path is not None else meta.get("dbc_path")
        self._dbc: dict[str, Any] | None = None
        if dbc is not None:
            try:
                self._dbc = {"path": os.fspath(dbc), "sha256": dbc_sha256(dbc)}
            except OSError as exc:
                raise LogError(dbc, "", f"cannot read the DBC to hash it: {exc}") from exc
        self._head: dict[str, Any] = {
            "schema": SIDECAR_SCHEMA,
            "log": self.path.name,
            "format": suffix,
            "created": datetime.now(UTC).isoformat(timespec="milliseconds"),
            "argv": list(sys.argv),
            "versions": package_versions(),
            "dbc": self._dbc,
            "run": jsonable(meta, non_finite=repr),
        }
        try:
            self._writer = can.Logger(self.path, **_writer_kwargs(suffix))
        except (OSError, ValueError, ImportError) as exc:
            raise LogError(self.path, "", f"cannot open the log for writing: {exc}") from exc
        try:  # the sidecar gets the log's permissions (who may read the log may read it)
            self._mode = stat.S_IMODE(self.path.stat().st_mode)
        except OSError:
            self._mode = 0o644
        try:
            self._write_sidecar(complete=False)
        except OSError as exc:
            self._writer.stop()
            raise LogError(self.sidecar, "", f"cannot write the sidecar: {exc}") from exc

    # -- recording ---------------------------------------------------------------------------

    def __call__(self, msg: can.Message, *, tx: bool | None = None) -> None:
        """Record one frame; ``tx=True`` marks it transmitted (default: ``not msg.is_rx``)."""
        is_tx = (not msg.is_rx) if tx is None else bool(tx)
        if self._clock is not None:
            t = float(self._clock())
        else:
            t = msg.timestamp if msg.timestamp else time.time()
        if t != msg.timestamp or is_tx == msg.is_rx:
            msg = copy.copy(msg)
            msg.timestamp = t
            msg.is_rx = not is_tx
        with self._lock:
            if self._closed or self.error is not None:
                return
            try:
                self._writer.on_message_received(msg)
                now = time.monotonic()
                if now - self._last_flush >= self._flush_interval:
                    self._flush()
                    self._last_flush = now
            except OSError as exc:  # disk full, file gone: stop logging, report on close
                self.error = f"{type(exc).__name__}: {exc}"
                return
            except Exception as exc:  # noqa: BLE001 - one frame the format cannot hold
                self.unlogged += 1
                self.unlogged_error = self.unlogged_error or f"{type(exc).__name__}: {exc}"
                return
            self.frames += 1
            if is_tx:
                self.tx += 1
            else:
                self.rx += 1
            self._ids[f"0x{msg.arbitration_id:X}"] += 1
            self._digest.update(msg)
            if self._first_t is None:
                self._first_t = t
            self._last_t = t

    on_message_received = __call__  # so a RunLog is also usable as a python-can Listener

    def _flush(self) -> None:
        f = getattr(self._writer, "file", None)
        if f is not None and not f.closed:
            f.flush()

    # -- closing ----------------------------------------------------------------------------

    def close(self) -> None:
        """Finish the log file and mark the sidecar complete (idempotent).

        Raises
        ------
        LogError
            If a frame could not be written during the run, or finishing the file failed.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.stop()
            except Exception as exc:  # noqa: BLE001
                self.error = self.error or f"{type(exc).__name__}: {exc}"
            try:
                self._write_sidecar(complete=self.error is None)
            except OSError as exc:
                self.error = self.error or f"cannot write the sidecar: {exc}"
        if self.error is not None:
            raise LogError(self.path, f"frame {self.frames}", f"logging failed: {self.error}")

    def _write_sidecar(self, *, complete: bool) -> None:
        data = dict(self._head)
        data.update(
            {
                "complete": complete,
                "closed": (
                    datetime.now(UTC).isoformat(timespec="milliseconds") if self._closed else None
                ),
                "frames": self.frames,
                "tx": self.tx,
                "rx": self.rx,
                "ids": dict(sorted(self._ids.items())),
                "frames_sha256": self._digest.hexdigest,
                "head_sha256": self._digest.head,
                "head_frames": DIGEST_HEAD_FRAMES,
                "first_timestamp": self._first_t,
                "last_timestamp": self._last_t,
                "error": self.error,
                "unlogged": self.unlogged,
                "unlogged_error": self.unlogged_error,
            }
        )
        _write_json_atomic(self.sidecar, data, self._mode)

    def __enter__(self) -> RunLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"RunLog({os.fspath(self.path)!r}, frames={self.frames})"


def _have_asammdf() -> bool:
    try:
        import asammdf  # noqa: F401
    except ImportError:
        return False
    return True


def _writer_kwargs(suffix: str) -> dict[str, Any]:
    if suffix == ".blf":
        # small containers: after a crash at most ~16 KiB of frames (~0.3 s) are lost
        return {"max_container_size": 16 * 1024}
    if suffix in _TEXT_SUFFIXES:
        return {"encoding": "utf-8"}
    return {}


# =============================================================================================
# reading
# =============================================================================================


@dataclasses.dataclass(frozen=True)
class LogContents:
    """What :func:`read_log` found.

    Attributes
    ----------
    path : Path
        The log file.
    messages : list of can.Message
        Every frame, in file order.
    sidecar : dict or None
        The parsed sidecar JSON (None for logs from other tools).
    complete : bool
        False when the writer did not finish the file (a crashed or killed run) or when
        ``partial=True`` stopped at a break.
    problem : str or None
        Why the log is incomplete or where a partial read stopped.
    """

    path: Path
    messages: list[can.Message]
    sidecar: dict[str, Any] | None
    complete: bool
    problem: str | None = None


def read_sidecar(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """Return the sidecar of log ``path`` (parsed), or None when there is none.

    Raises
    ------
    LogError
        The sidecar exists but is not valid JSON (names its line and column).
    """
    return load_sidecar(sidecar_path(path), missing_ok=True)


def load_sidecar(
    json_path: str | os.PathLike[str], *, missing_ok: bool = False
) -> dict[str, Any] | None:
    """Parse a sidecar JSON file given by its own path (e.g. another log's, for a capture).

    A configuration recorded by an older hilbridge (``run.config`` with keys retired since)
    is upgraded as it is read (:func:`hilbridge.config.upgrade_recorded`): the retired keys
    are dropped and what was done is listed under :data:`UPGRADE_NOTES` (``rerun`` and
    ``report`` print it as warnings), which the file itself does not hold.

    Raises
    ------
    LogError
        The file is missing (unless ``missing_ok``), unreadable or not a JSON object.
    """
    side = Path(json_path)
    try:
        text = side.read_text(encoding="utf-8")
    except FileNotFoundError:
        if missing_ok:
            return None
        raise LogError(side, "", "no such sidecar file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(side, "", f"cannot read the sidecar: {exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LogError(side, f"line {exc.lineno} column {exc.colno}", exc.msg) from exc
    if not isinstance(data, dict):
        raise LogError(side, "", "the sidecar is not a JSON object")
    return _upgrade(data)


#: Key of a sidecar read by :func:`load_sidecar` that lists how an older sidecar's
#: configuration was upgraded (one note per retired key dropped).
UPGRADE_NOTES = "upgrade_notes"


def _upgrade(data: dict[str, Any]) -> dict[str, Any]:
    run = data.get("run")
    if not (isinstance(run, dict) and isinstance(run.get("config"), dict)):
        return data  # no configuration, or a malformed one the reader reports
    from hilbridge.config import upgrade_recorded  # config is not needed to write logs

    table, notes = upgrade_recorded(run["config"])
    if not notes:
        return data
    return {**data, "run": {**run, "config": table}, UPGRADE_NOTES: list(notes)}


@dataclasses.dataclass(frozen=True)
class SidecarCheck:
    """What :func:`check_sidecar` found.

    Attributes
    ----------
    refused : str or None
        Why the sidecar is not this log's (another run, another schema); None if it is.
    warning : str or None
        The sidecar is this log's, but the log's frames changed after the recording
        (an edited or corrupted file): the frames differ after its first
        :data:`DIGEST_HEAD_FRAMES`.
    """

    refused: str | None = None
    warning: str | None = None


def check_sidecar(contents: LogContents, sidecar: dict[str, Any] | None) -> SidecarCheck:
    """Check that ``sidecar`` describes the frames of ``contents`` (a log just read).

    Refused: another schema; frames whose SHA-256 (:class:`FrameDigest`) differs from the
    recorded one already in the first :data:`DIGEST_HEAD_FRAMES` (the whole log when
    shorter), which is where two runs of other configurations, noise or seeds part (checked
    first, since two runs can also record a few frames more or less at their ends); for a
    complete sidecar and a complete log, another frame count or another number of frames of
    an ID; a log cut short is checked on those first frames alone. A sidecar written
    before the digest was recorded is checked on the time span of its frames instead (a
    capture of a replay does not keep that: it needs ``--force``). Frames that differ only
    later give a warning: the same run, edited or corrupted after the recording.
    """
    if sidecar is None:
        return SidecarCheck()
    schema = sidecar.get("schema")
    if schema != SIDECAR_SCHEMA:
        return SidecarCheck(f"its schema is {schema!r}, this hilbridge reads {SIDECAR_SCHEMA!r}")
    digest = FrameDigest.of(contents.messages)
    head = sidecar.get("head_sha256")
    head_differs = isinstance(head, str) and digest.head is not None and head != digest.head
    another_run = (
        f"the log's first {DIGEST_HEAD_FRAMES} frames are not the ones it records "
        "(SHA-256 differs): another run"
    )
    if head_differs:  # checked before the counts: how many frames two runs record can differ
        return SidecarCheck(another_run)
    if not (contents.complete and sidecar.get("complete") is True):
        return SidecarCheck(None)
    expected = sidecar.get("frames")
    if type(expected) is int and expected != len(contents.messages):
        return SidecarCheck(f"it records {expected} frames, the log holds {len(contents.messages)}")
    ids = sidecar.get("ids")
    if isinstance(ids, dict):
        seen = Counter(f"0x{m.arbitration_id:X}" for m in contents.messages)
        for key in sorted(set(ids) | set(seen)):
            if ids.get(key, 0) != seen.get(key, 0):
                return SidecarCheck(
                    f"it records {ids.get(key, 0)} frames of ID {key}, the log holds "
                    f"{seen.get(key, 0)}"
                )
    recorded = sidecar.get("frames_sha256")
    if isinstance(recorded, str):
        if recorded == digest.hexdigest:
            return SidecarCheck()
        if head_differs or digest.head is None:  # differs early (or a short log differs)
            return SidecarCheck(another_run.replace(f"first {DIGEST_HEAD_FRAMES} ", ""))
        return SidecarCheck(
            warning=f"its first {DIGEST_HEAD_FRAMES} frames match, later ones differ from the "
            "recording (SHA-256): edited or corrupted after the run?"
        )
    # an older sidecar without the digest: the time span of the frames is all that
    # tells another run of the same length apart
    first, last = sidecar.get("first_timestamp"), sidecar.get("last_timestamp")
    if isinstance(first, int | float) and isinstance(last, int | float) and contents.messages:
        span = contents.messages[-1].timestamp - contents.messages[0].timestamp
        if abs((last - first) - span) > 1e-3:
            return SidecarCheck(
                f"it records frames over {last - first:.3f} s, the log's span "
                f"{span:.3f} s (a sidecar without frame digest: another run?)"
            )
    return SidecarCheck()


class _BreakError(Exception):
    """Internal: where and why reading stopped."""

    def __init__(self, where: str, message: str) -> None:
        super().__init__(message)
        self.where = where
        self.message = message


class _LineTracker:
    """A text file, decoded line by line, that knows which line the reader is on.

    Decoding per line (not per buffer) puts a non-UTF-8 byte on its true line number.
    """

    def __init__(self, f: IO[bytes]) -> None:
        self._f = f
        self.lineno = 0
        self.line = ""
        self.eof_mid_line = False

    def __iter__(self) -> _LineTracker:
        return self

    def __next__(self) -> str:
        raw = self._f.readline()
        if not raw:
            raise StopIteration
        self.lineno += 1
        if not raw.endswith(b"\n"):
            self.eof_mid_line = True
        line = raw.decode("utf-8")
        self.line = line
        return line

    def read(self, size: int = -1) -> str:  # readers of other formats may use read()
        return "".join(self)

    def readline(self, size: int = -1) -> str:
        return next(self, "")

    def close(self) -> None:
        self._f.close()

    @property
    def closed(self) -> bool:
        return self._f.closed


class _ByteTracker:
    """A binary file that knows the offset of the last read and sees short reads."""

    def __init__(self, f: IO[bytes], eof_probe: int) -> None:
        self._f = f
        self._eof_probe = eof_probe
        self.offset = 0
        self.last_start = 0
        self.short: tuple[int, int, int] | None = None  # (offset, wanted, got)

    def read(self, n: int | None = -1) -> bytes:
        self.last_start = self.offset
        data = self._f.read(-1 if n is None else n)
        self.offset += len(data)
        # an empty read of one object header is the normal end of file
        eof_probe = len(data) == 0 and n == self._eof_probe
        if n is not None and n > 0 and len(data) < n and self.short is None and not eof_probe:
            self.short = (self.last_start, n, len(data))
        return data

    def seekable(self) -> bool:
        return False

    def tell(self) -> int:
        return self.offset

    def close(self) -> None:
        self._f.close()

    @property
    def closed(self) -> bool:
        return self._f.closed


def _check_message(msg: can.Message) -> str | None:
    """Return why a frame read from a log is malformed, or None when it is sound."""
    if not math.isfinite(msg.timestamp):
        return f"timestamp is not finite ({msg.timestamp})"
    if msg.is_error_frame:
        return None
    max_id = 0x1FFFFFFF if msg.is_extended_id else 0x7FF
    if not 0 <= msg.arbitration_id <= max_id:
        return f"arbitration id 0x{msg.arbitration_id:X} out of range"
    if msg.is_remote_frame:
        return None
    if msg.is_fd:
        if len(msg.data) > 64:
            return f"{len(msg.data)} data bytes in a CAN FD frame"
        return None
    if msg.dlc > 8 or len(msg.data) != msg.dlc:
        return (
            f"frame 0x{msg.arbitration_id:X} has DLC {msg.dlc} but {len(msg.data)} data bytes"
            " (line or record cut short?)"
        )
    return None


def _open_text(path: Path) -> IO[bytes]:
    if path.suffix.lower() == ".gz":
        return cast(IO[bytes], gzip.open(path, "rb"))
    return path.open("rb")


def _read_frames(path: Path, out: list[can.Message]) -> tuple[bool, str | None]:
    """Append every frame of ``path`` to ``out``; return (writer finished?, why not).

    Raises :class:`_BreakError` where the file is truncated or corrupt (frames before the
    break are already in ``out``).
    """
    suffix = log_suffix(path)
    try:
        reader_cls = can.io.player.MESSAGE_READERS[suffix]
    except KeyError:
        raise _BreakError("", f"unknown log format {suffix!r} (not one of python-can's)") from None

    if suffix == ".blf":
        return _read_blf(path, out)

    if suffix in _TEXT_SUFFIXES:
        tracker = _LineTracker(_open_text(path))
        last_msg_line = 0
        try:
            reader = reader_cls(tracker)  # type: ignore[arg-type]
            for msg in reader:
                problem = _check_message(msg)
                if problem is not None:
                    raise _BreakError(f"line {tracker.lineno}", problem)
                out.append(msg)
                last_msg_line = tracker.lineno
        except _BreakError:
            raise
        except UnicodeDecodeError as exc:
            raise _BreakError(f"line {tracker.lineno}", f"not UTF-8 text: {exc.reason}") from exc
        except (EOFError, gzip.BadGzipFile) as exc:
            raise _BreakError(
                f"line {tracker.lineno}", f"compressed file cut short: {exc}"
            ) from exc
        except Exception as exc:  # noqa: BLE001 - python-can's parsers raise anything
            cut = " (the file ends in the middle of this line: truncated)"
            raise _BreakError(
                f"line {tracker.lineno}",
                f"cannot parse {tracker.line.strip()[:80]!r} ({type(exc).__name__}: {exc})"
                + (cut if tracker.eof_mid_line else ""),
            ) from exc
        finally:
            tracker.close()
        end_seen = tracker.line.strip().lower() == "end triggerblock"
        if tracker.eof_mid_line and not end_seen:
            if last_msg_line == tracker.lineno:
                out.pop()  # the cut line may have parsed into a frame with a wrong payload
            raise _BreakError(
                f"line {tracker.lineno}",
                "the file ends in the middle of a line (truncated)",
            )
        if suffix == ".asc" and not end_seen:
            return False, "no 'End TriggerBlock' line: the writer did not finish"
        return True, None

    # other formats (.mf4, .db, ...): no finer position than the frame index
    try:
        with reader_cls(path) as reader:
            for msg in reader:
                problem = _check_message(msg)
                if problem is not None:
                    raise _BreakError(f"frame {len(out)}", problem)
                out.append(msg)
    except _BreakError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise _BreakError(f"frame {len(out)}", f"{type(exc).__name__}: {exc}") from exc
    return True, None


def _read_blf(path: Path, out: list[can.Message]) -> tuple[bool, str | None]:
    size = path.stat().st_size
    header_size = can.io.blf.FILE_HEADER_STRUCT.size
    if size < header_size:
        raise _BreakError("byte offset 0", f"not a BLF file: {size} bytes, shorter than the header")
    f = path.open("rb")
    tracker = _ByteTracker(f, eof_probe=can.io.blf.OBJ_HEADER_BASE_STRUCT.size)
    try:
        try:
            reader = can.io.blf.BLFReader(tracker)  # type: ignore[arg-type]
        except Exception as exc:  # noqa: BLE001
            raise _BreakError(
                "byte offset 0", f"not a BLF file ({exc or type(exc).__name__})"
            ) from exc
        try:
            for msg in reader:
                problem = _check_message(msg)
                if problem is not None:
                    raise _BreakError(f"byte offset {tracker.last_start}", problem)
                out.append(msg)
        except _BreakError:
            raise
        except Exception as exc:  # noqa: BLE001 - BLFParseError, zlib.error, struct.error
            raise _BreakError(
                f"byte offset {tracker.last_start}",
                f"corrupt BLF object ({type(exc).__name__}: {exc or 'bad signature'})",
            ) from exc
    finally:
        tracker.close()
    if tracker.short is not None:
        off, wanted, got = tracker.short
        raise _BreakError(
            f"byte offset {off}",
            f"the file ends inside a record (needed {wanted} bytes, found {got}): truncated",
        )
    unfinished = reader.file_size in (0, can.io.blf.FILE_HEADER_SIZE) and size > reader.file_size
    if reader.object_count == 0 and unfinished:
        # python-can writes the real header only on stop(): a killed writer leaves this one
        return False, "BLF header not finalised: the writer did not finish"
    if reader.file_size != size:
        raise _BreakError(
            f"byte offset {min(size, reader.file_size)}",
            f"the BLF header says {reader.file_size} bytes, the file has {size}",
        )
    return True, None


def read_log(path: str | os.PathLike[str], *, partial: bool = False) -> LogContents:
    """Read a whole CAN log (and its sidecar), checking it as it goes.

    Parameters
    ----------
    path : str or os.PathLike
        A log in any format python-can reads (``.blf``, ``.asc``, ``.log``, ...),
        written by hilbridge, ``candump -L`` or ``can.logger``.
    partial : bool
        Keep the frames before a break instead of raising; ``complete`` is then False and
        ``problem`` says where it broke.

    Returns
    -------
    LogContents

    Raises
    ------
    LogError
        The file is missing, of an unknown format, truncated or corrupt (the message names
        the file and the line / byte offset / frame where it broke), or its frame count
        differs from a complete sidecar's.
    """
    p = Path(path)
    if p.is_dir():
        raise LogError(p, "", "is a directory, not a log file")
    if not p.is_file():
        raise LogError(p, "", "no such log file" if not p.exists() else "not a regular file")
    sidecar = read_sidecar(p)
    messages: list[can.Message] = []
    try:
        complete, problem = _read_frames(p, messages)
    except _BreakError as brk:
        if not partial or (not messages and brk.where in ("", "byte offset 0")):
            raise LogError(
                p, brk.where, brk.message, partial_helps=bool(messages)
            ) from brk.__cause__
        return LogContents(p, messages, sidecar, False, f"{brk.where}: {brk.message}")
    except OSError as exc:
        raise LogError(p, "", f"cannot read: {exc}") from exc
    if sidecar is not None:
        if sidecar.get("complete") is False:
            complete = False
            problem = problem or "the sidecar says the run did not close its log"
        expected = sidecar.get("frames")
        if complete and type(expected) is int and expected != len(messages):
            where = f"frame {len(messages)}"
            msg = f"the sidecar records {expected} frames, the file holds {len(messages)}"
            if not partial:
                raise LogError(p, where, msg + " (truncated?)", partial_helps=bool(messages))
            return LogContents(p, messages, sidecar, False, f"{where}: {msg}")
    return LogContents(p, messages, sidecar, complete, problem)
