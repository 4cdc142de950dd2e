"""Reading a result bundle's files as untrusted input: its own regular files only, streaming,
within limits.

A bundle may come from anyone. What is opened through a ``Folder`` is one of its own entries (a
plain name, never through a link) and of the kind expected (a FIFO would block a read for ever, a
device or a link could be anything on this machine); gzip files are inflated as they are read, so
a bomb is stopped at a limit, never inflated whole. backend/bundles.py checks what the rows say.
"""

from __future__ import annotations

import csv
import errno
import gzip
import io
import os
import stat
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO


class BundleError(ValueError):
    """A bundle that cannot be read or imported; the message says why."""


# What one bundle may make an import read. The shipped study (results/crfn-quick-v1/, 24 runs)
# measures 2.6 KB for its largest JSON file; 0.43 MB compressed and 7.3 MB inflated for its
# largest gzip file (a run's 9,000 test records); 187 MB inflated in all.
MAX_JSON_BYTES = 4 * 2**20  # a JSON file: room for 20,000 characters of notes, long errors
MAX_GZIP_BYTES = 64 * 2**20  # a gzip file as stored: 150 times the study's largest
# A gzip file inflated: 35 times the study's largest (a paper-length run's test records, or a
# quick run's with --all-episodes). A bomb inflates 6,000-fold: reading stops at this limit.
MAX_INFLATED_BYTES = 256 * 2**20
# Every file of a bundle, inflated: an import holds all its rows until the one transaction
# writes them (about twice these bytes in memory), so a larger study ships as several bundles.
MAX_BUNDLE_BYTES = 512 * 2**20
# A line of points or episodes: the longest trajectory a config allows (10,000 steps) is
# about 0.2 MB of JSON; the gzip reader hands out lines no longer than this.
MAX_LINE_BYTES = 2**20


@dataclass
class Budget:
    """The inflated bytes a bundle may still hand the import (MAX_BUNDLE_BYTES in all)."""

    left: int

    def take(self, size: int, shown: Path) -> None:
        self.left -= size
        if self.left < 0:
            raise BundleError(
                f"{shown}: the bundle passes {MAX_BUNDLE_BYTES:,} inflated bytes in all "
                "(export its runs into several bundles)"
            )


class Folder:
    """A folder of the bundle, held open: what is opened through it is one of its own entries
    (a plain name, never through a link) and of the kind expected (a FIFO would block a read
    for ever, a device or a link could be anything on this machine)."""

    def __init__(self, fd: int, shown: Path, budget: Budget):
        self.fd, self.shown, self.budget = fd, shown, budget

    @classmethod
    def root(cls, path: Path) -> Folder:
        """The bundle folder itself: the one path given, followed where it leads."""
        try:
            fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        except OSError:
            raise BundleError(
                f"{path} is not a folder (give the folder `avnav bundle export` wrote)"
            ) from None
        return cls(fd, path, Budget(MAX_BUNDLE_BYTES))

    def folder(self, name: str) -> Folder:
        shown = self.shown / name
        self._check(name, stat.S_ISDIR, "a folder", shown)
        fd = self._open(name, os.O_DIRECTORY, shown)
        return Folder(fd, shown, self.budget)

    def file(self, name: str, limit: int, what: str = "bytes") -> BinaryIO:
        """One of its regular files, of at most ``limit`` bytes as stored."""
        shown = self.shown / name
        self._check(name, stat.S_ISREG, "a regular file", shown)
        f = os.fdopen(self._open(name, os.O_NONBLOCK, shown), "rb")
        info = os.fstat(f.fileno())  # what was opened, should it have been swapped meanwhile
        if not stat.S_ISREG(info.st_mode):
            f.close()
            raise BundleError(f"{shown}: not a regular file")
        if info.st_size > limit:
            f.close()
            raise BundleError(f"{shown}: {info.st_size:,} {what}, more than the {limit:,} allowed")
        return f

    def _check(self, name: str, is_kind, kind: str, shown: Path) -> None:
        try:
            mode = os.stat(name, dir_fd=self.fd, follow_symlinks=False).st_mode
        except FileNotFoundError:
            raise BundleError(f"{shown} is missing: not a complete bundle") from None
        except OSError as exc:
            raise BundleError(f"{shown}: {exc.strerror}") from None
        if stat.S_ISLNK(mode):
            raise BundleError(f"{shown}: a symbolic link (a bundle holds its own files only)")
        if not is_kind(mode):
            raise BundleError(f"{shown}: not {kind}")

    def _open(self, name: str, flags: int, shown: Path) -> int:
        try:
            return os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | flags, dir_fd=self.fd)
        except OSError as exc:
            link = exc.errno == errno.ELOOP
            raise BundleError(f"{shown}: {'a symbolic link' if link else exc.strerror}") from None

    def close(self) -> None:
        os.close(self.fd)

    def __enter__(self) -> Folder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Inflated(io.RawIOBase):
    """A gzip file's bytes as they inflate, refused as soon as they pass the limits: a bomb
    is stopped after MAX_INFLATED_BYTES, never inflated whole."""

    def __init__(self, f: BinaryIO, shown: Path, budget: Budget):
        self._gzip = gzip.GzipFile(fileobj=f, mode="rb")
        self._shown, self._budget, self._size = shown, budget, 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        size = self._gzip.readinto(buffer)
        self._size += size
        if self._size > MAX_INFLATED_BYTES:
            raise BundleError(
                f"{self._shown}: inflates past {MAX_INFLATED_BYTES:,} bytes, more than a "
                "bundle file may hold"
            )
        self._budget.take(size, self._shown)
        return size


def lines(folder: Folder, name: str) -> Iterator[tuple[int, bytes]]:
    """(number, bytes) of each line of one of the folder's gzip files."""
    shown = folder.shown / name
    with folder.file(name, MAX_GZIP_BYTES, "bytes compressed") as f:
        reader = io.BufferedReader(Inflated(f, shown, folder.budget))
        number = 0
        try:
            while line := reader.readline(MAX_LINE_BYTES + 1):
                number += 1
                if len(line) > MAX_LINE_BYTES:
                    raise BundleError(
                        f"{shown} line {number}: longer than {MAX_LINE_BYTES:,} bytes"
                    )
                yield number, line
        except (OSError, EOFError, zlib.error) as exc:  # not gzip, cut short, corrupt
            raise BundleError(f"{shown}: not a whole gzip file ({exc})") from None


def json_bytes(folder: Folder, name: str) -> bytes:
    with folder.file(name, MAX_JSON_BYTES) as f:
        data = f.read(MAX_JSON_BYTES + 1)  # no more, should it have grown since
    if len(data) > MAX_JSON_BYTES:
        raise BundleError(
            f"{folder.shown / name}: {len(data):,} bytes, more than the {MAX_JSON_BYTES:,} allowed"
        )
    folder.budget.take(len(data), folder.shown / name)
    return data


def csv_rows(folder: Folder, name: str) -> Iterator[tuple[int, list[str]]]:
    shown = folder.shown / name
    texts = (text(number, line, shown) for number, line in lines(folder, name))
    reader = csv.reader(texts)
    try:
        for fields in reader:
            yield reader.line_num, fields
    except csv.Error as exc:
        raise BundleError(f"{shown} line {reader.line_num}: not a CSV row ({exc})") from None


def text(number: int, line: bytes, shown: Path) -> str:
    try:
        return line.decode("utf-8")
    except UnicodeDecodeError:
        raise BundleError(f"{shown} line {number}: not UTF-8 text") from None
