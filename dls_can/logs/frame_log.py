"""Recording CAN frames to python-can log files that survive a stop or a crash.

python-can's writers buffer: the BLF writer keeps up to 128 KiB in memory before it compresses a
container, and text writers sit behind a file buffer. A crash would lose all of that. The
:class:`FrameRecorder` wraps the writers python-can picks by suffix (``.blf``, ``.log`` for
candump, ``.asc``, ``.csv``, ``.trc``) and pushes everything to the operating system at least
every ``flush_interval`` seconds, so a crash loses at most that much; the files read back with
python-can's own readers (a BLF file whose header was never rewritten still iterates, since
python-can's reader walks the objects to end of file). With ``max_bytes`` the files rotate, as a
daemon that runs for days needs (:class:`~dls_can.logs.log_parts.LogParts`: a crash at any
point leaves every finished part complete and the current one readable), in any format.
A live recording never overwrites an existing file. With ``atomic`` (a recording made in one
go, as the bench's) the frames go to a temporary file in the same folder, renamed into place
at :meth:`FrameRecorder.close`, so the named file is never a partial one: a recording that did
not finish (:meth:`FrameRecorder.abort`, or leaving the ``with`` block by an exception, Ctrl-C
included) leaves the named file as it was and removes the temporary one, or keeps it under a
name of its own, :func:`partial_path` (``rec.partial.blf``), if asked to. An atomic recording
is not flushed on the clock (nobody reads the temporary file), so the bytes of a BLF file do
not depend on when its containers were flushed: the same frames give the same file.

With ``retry_s`` (the daemon's recording) a failing disk never reaches the caller: failures and
frames not recorded are counted (:meth:`FrameRecorder.health`) and a new part is tried later
(see :mod:`~dls_can.logs.log_parts`). With ``deferred`` (the daemon's too) a write only hands
the frame to the writer; flushing, rotating and opening parts wait for
:meth:`FrameRecorder.maintain`, which a real-time loop calls where it has time to spare.

SQLite is not offered: python-can's ``SqliteWriter`` was seen to drop frames still queued at stop.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from types import TracebackType

import can

from dls_can.errors import ConfigError
from dls_can.logs.log_formats import RECORDABLE_SUFFIXES
from dls_can.logs.log_parts import LogParts, RecordingHealth, flush_writer
from dls_can.logs.mf4 import MF4_SUFFIX, require_asammdf


def partial_path(path: Path) -> Path:
    """Where an unfinished atomic recording is kept: ``rec.blf`` -> ``rec.partial.blf``."""
    return path.with_name(f"{path.stem}.partial{path.suffix}")


class FrameRecorder:
    """Write frames to one or more log files, flushed at least every ``flush_interval`` s."""

    def __init__(
        self,
        paths: Iterable[Path | str],
        *,
        flush_interval: float = 1.0,
        max_bytes: int = 0,
        clock: Callable[[], float] = time.monotonic,
        atomic: bool = False,
        retry_s: float | None = None,
        deferred: bool = False,
    ) -> None:
        self.paths = [Path(p) for p in paths]
        if not self.paths:
            raise ConfigError("Expected at least one log file to record to, but got none")
        for path in self.paths:
            if path.suffix.lower() not in RECORDABLE_SUFFIXES:
                raise ConfigError(
                    f'Expected log file "{path}" to end in one of {", ".join(RECORDABLE_SUFFIXES)}'
                    f', but got "{path.suffix}"'
                )
            if path.exists() and not atomic:
                raise ConfigError(f'Expected log file "{path}" to be new, but it exists; '
                                  "refusing to overwrite a recording")
            if path.suffix.lower() == MF4_SUFFIX:
                require_asammdf(path, "writing")
            path.parent.mkdir(parents=True, exist_ok=True)
        if atomic and max_bytes:
            raise ConfigError("Expected either atomic recording or rotation, but got both")
        for path in self.paths:
            if max_bytes and path.suffix.lower() == MF4_SUFFIX:
                raise ConfigError(
                    f'Expected a log format that can rotate for "{path}" (blf, log, asc, csv, '
                    "trc), but got MF4, which is written whole when recording stops: record "
                    "MF4 without rotation (--log-max-bytes 0)")
        self._temporary: list[Path] = []
        if atomic:
            for path in self.paths:
                handle, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                                suffix=f".tmp{path.suffix}")
                os.close(handle)
                self._temporary.append(Path(name))
        try:
            self._writers: list[can.Listener] = (
                [can.Logger(p) for p in self._temporary] if atomic
                else [LogParts(p, max_bytes, retry_s=retry_s, clock=clock, deferred=deferred)
                      for p in self.paths])
        except BaseException:
            self._remove_temporary()
            raise
        self._deferred = deferred
        self._flush_interval = math.inf if atomic else flush_interval
        self._clock = clock
        self._last_flush = clock()
        self.frames_written = 0
        self._closed = False

    def write(self, msg: can.Message) -> None:
        """Record one frame; flushes to the OS when ``flush_interval`` has passed."""
        for writer in self._writers:
            writer.on_message_received(msg)
        self.frames_written += 1
        if not self._deferred and self._clock() - self._last_flush >= self._flush_interval:
            self.flush()

    def write_many(self, msgs: Iterable[can.Message]) -> None:
        """Record several frames (then at most one flush)."""
        for msg in msgs:
            for writer in self._writers:
                writer.on_message_received(msg)
            self.frames_written += 1
        if not self._deferred and self._clock() - self._last_flush >= self._flush_interval:
            self.flush()

    def maintain(self) -> None:
        """With ``deferred``, the file work the writes left: rotate, publish a new part, retry
        after a failure, flush when ``flush_interval`` has passed. A real-time loop calls it
        where it has time (the daemon: right after a tick's frame was sent and recorded)."""
        if not self._deferred:
            return
        for writer in self._writers:
            if isinstance(writer, LogParts):
                writer.maintain()
        if self._clock() - self._last_flush >= self._flush_interval:
            self.flush()

    def flush(self, *, sync: bool = False) -> None:
        """Push buffered frames to the OS (and to disk with ``sync``) without closing."""
        for writer in self._writers:
            flush_writer(writer, sync=sync)
        self._last_flush = self._clock()

    def close(self) -> None:
        """Flush and close every file (BLF headers rewritten with the final counts).

        Atomic: the temporary files then replace the named ones. If a writer fails to close
        (a full disk), every named file stays as it was, the temporary ones are removed and the
        error is raised.
        """
        if self._closed:
            return
        failure = self._stop_writers()
        try:
            if failure is not None:
                raise failure
            umask = os.umask(0)
            os.umask(umask)
            for temporary, path in zip(self._temporary, self.paths, strict=False):
                os.chmod(temporary, 0o666 & ~umask)
                os.replace(temporary, path)
        finally:
            self._remove_temporary()  # none left after the renames; all of them after a failure

    def abort(self, *, keep_partial: bool = False) -> list[Path]:
        """Close a recording that did not finish (interrupted, or its run failed).

        Atomic: the named files stay as they were; the temporary files are removed, or with
        ``keep_partial`` closed readable and renamed to :func:`partial_path` (replacing an older
        partial recording of that name). Returns the partial files kept. A writer that fails to
        close here is not raised (the caller is handling the run's own error): nothing is kept
        then. Not atomic: the same as :meth:`close` (a live recording is the frames so far).
        """
        if self._closed:
            return []
        if not self._temporary:
            self.close()
            return []
        failure = self._stop_writers()
        kept = []
        try:
            if keep_partial and failure is None:
                umask = os.umask(0)
                os.umask(umask)
                for temporary, path in zip(self._temporary, self.paths, strict=True):
                    os.chmod(temporary, 0o666 & ~umask)
                    os.replace(temporary, partial_path(path))
                    kept.append(partial_path(path))
        finally:
            self._remove_temporary()
        return kept

    def _stop_writers(self) -> BaseException | None:
        """Stop every writer (all of them, even after one fails); the first failure."""
        self._closed = True
        failure: BaseException | None = None
        for writer in self._writers:
            try:
                writer.stop()
            except BaseException as exc:
                failure = failure or exc
        return failure

    def _remove_temporary(self) -> None:
        for temporary in self._temporary:
            temporary.unlink(missing_ok=True)

    def health(self) -> RecordingHealth:
        """Failures and frames not recorded, summed over the files (recording: all of them)."""
        total = RecordingHealth()
        for writer in self._writers:
            if isinstance(writer, LogParts):
                h = writer.health
                total.failures += h.failures
                total.frames_dropped += h.frames_dropped
                total.recording = total.recording and h.recording
                total.parts += h.parts
                total.last_error = h.last_error or total.last_error
        return total

    @property
    def files(self) -> list[Path]:
        """Every file recorded to so far, rotated parts included, in order."""
        return [part for writer in self._writers if isinstance(writer, LogParts)
                for part in writer.parts] or list(self.paths)

    def __enter__(self) -> FrameRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
