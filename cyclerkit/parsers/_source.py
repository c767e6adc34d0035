"""Where the bytes of a text export come from: the file itself (memory-mapped
for the bulk read), or - for UTF-16 exports and bodies repaired after a bad
byte - a UTF-8 copy held in memory.  Every reader of the body goes through
:class:`Source`, so the transcoded and the plain case behave the same."""
from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from ..errors import ParseError


class Source:
    """The bytes of a text export.

    Parameters
    ----------
    path
        File the bytes come from (named in every message).
    data
        The whole content as UTF-8 bytes when it is not the file's own bytes
        (a transcoded UTF-16 export); ``None`` reads the file.
    """

    def __init__(self, path: str | Path, data: bytes | None = None):
        self.path = str(path)
        self.data = data
        self._size: int | None = None

    @property
    def in_memory(self) -> bool:
        return self.data is not None

    @property
    def size(self) -> int:
        if self.data is not None:
            return len(self.data)
        if self._size is None:
            try:
                self._size = Path(self.path).stat().st_size
            except OSError as exc:
                raise ParseError(self.path, f"cannot read the file: {exc.strerror or exc}") from None
        return self._size

    def read(self, offset: int = 0, n: int = -1) -> bytes:
        """*n* bytes from *offset* (all to the end for ``n < 0``)."""
        if self.data is not None:
            return self.data[offset:] if n < 0 else self.data[offset: offset + n]
        try:
            with open(self.path, "rb") as fh:
                fh.seek(offset)
                return fh.read() if n < 0 else fh.read(n)
        except OSError as exc:
            raise ParseError(self.path, f"cannot read the file: {exc.strerror or exc}") from None

    def tail(self, n: int, start: int = 0) -> bytes:
        """The last *n* bytes, not reaching before *start*."""
        return self.read(max(start, self.size - n))

    def stream(self, offset: int = 0):
        """A pyarrow input stream positioned at *offset*: the file read in
        blocks (as fast as a memory map for pyarrow's parallel reader, and the
        file's pages do not count in the process's memory: half the peak on a
        large export), a buffer reader for bytes in memory."""
        if self.data is not None:
            return pa.BufferReader(pa.py_buffer(self.data)[offset:])
        f = pa.OSFile(self.path, "r")
        f.seek(offset)
        return f

    def ends_with_newline(self) -> bool:
        if self.size == 0:
            return True
        return self.read(self.size - 1, 1) == b"\n"


class Body:
    """The data part of an export (from the first data line to the end).

    ``data`` is set when the body is not a plain slice of :class:`Source`:
    a filtered hierarchical export, or a body whose bad bytes were replaced.
    """

    def __init__(self, source: Source, offset: int, data: bytes | None = None):
        self.source, self.offset, self.data = source, offset, data
        self._bytes: bytes | None = data

    @property
    def path(self) -> str:
        return self.source.path

    def stream(self):
        if self.data is not None:
            return pa.BufferReader(pa.py_buffer(self.data))
        return self.source.stream(self.offset)

    @property
    def bytes(self) -> bytes:
        """The body as bytes (read on demand: error and warning paths)."""
        if self._bytes is None:
            self._bytes = self.source.read(self.offset)
        return self._bytes

    def replaced(self, data: bytes) -> "Body":
        """The same body with other bytes (a repaired copy)."""
        return Body(self.source, self.offset, data)

    def ends_with_newline(self) -> bool:
        if self.data is not None:
            return not self.data or self.data.endswith(b"\n")
        return self.source.ends_with_newline()

    @property
    def plain(self) -> bool:
        """True when the body is the file's own bytes (streamable from disk)."""
        return self.data is None


__all__ = ["Source", "Body"]
