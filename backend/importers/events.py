"""TensorBoard event files, read without TensorFlow: the TFRecord frames, checked with a C
CRC32C, each parsed with TensorBoard's own ``Event`` protobuf class.

A frame is ``length`` (uint64, little-endian), the masked CRC32C of those 8 bytes, ``length``
bytes of a serialized ``Event``, and their masked CRC32C. TensorBoard's stock loader
(``event_file_loader.EventFileLoader``) checks the CRCs in pure Python: 100,000 scalars took
3.5 s on this project's 2-core machine, against 0.56 s here (docs/BENCHMARKS.md, "Imports").

A file is read from an offset, so a growing file (``--follow``) is read on from where the last
read stopped. A frame cut short by the end of the file (a writer mid-write, or killed while
writing) ends a read without consuming it: the next read tries it again, and the last read
reports it. A frame whose checksum fails ends the file's reading for good (the frames after it
cannot be found reliably), and says so.
"""

from __future__ import annotations

import math
import mmap
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import crc32c
from tensorboard.compat.proto import event_pb2

EVENT_GLOB = "events.out.tfevents.*"
_MASK_DELTA = 0xA282EAD8
_HEADER = struct.Struct("<QI")
_CRC = struct.Struct("<I")
# The summary kinds that are not scalars, in words (a note names them; they are not imported).
KINDS = {
    "image": "image",
    "histo": "histogram",
    "audio": "audio",
    "obsolete_old_style_histogram": "histogram",
    "tensor": "tensor",
}
NON_SCALAR_PLUGINS = {
    "images": "image",
    "histograms": "histogram",
    "audio": "audio",
    "text": "text",
    "pr_curves": "PR curve",
    "mesh": "mesh",
    "custom_scalar": "layout",
    "graph": "graph",
}


def masked_crc(data) -> int:
    crc = crc32c.crc32c(data)
    return ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + _MASK_DELTA) & 0xFFFFFFFF


def frame(data: bytes) -> bytes:
    """One record as a TFRecord frame (the benchmark and tests write files with it)."""
    header = struct.pack("<Q", len(data))
    return header + _CRC.pack(masked_crc(header)) + data + _CRC.pack(masked_crc(data))


@dataclass
class EventFile:
    """One event file and how far it has been read."""

    path: Path
    offset: int = 0  # bytes read: the next frame starts here
    records: int = 0
    broken: str | None = None  # why the file is read no further (a failed checksum)
    cut: bool = False  # the last read stopped at a frame cut short by the end of the file

    def records_after(self) -> Iterator[bytes]:
        """The complete frames' data after ``offset``, each checked; advances ``offset``."""
        self.cut = False
        if self.broken is not None:
            return
        try:
            size = self.path.stat().st_size
        except OSError:
            return  # removed while following: what was read stays
        if size <= self.offset:
            return
        with open(self.path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            size, pos = len(mm), self.offset
            while pos + 12 <= size:
                length, header_crc = _HEADER.unpack_from(mm, pos)
                if masked_crc(mm[pos : pos + 8]) != header_crc:
                    self.broken = f"the frame at byte {pos:,} fails its length's checksum"
                    return
                start, end = pos + 12, pos + 12 + length
                if end + 4 > size:
                    break
                data = mm[start:end]
                if masked_crc(data) != _CRC.unpack_from(mm, end)[0]:
                    self.broken = f"the frame at byte {pos:,} fails its checksum"
                    return
                pos = self.offset = end + 4
                self.records += 1
                yield data
            self.cut = pos < size


@dataclass
class Scalars:
    """What the events of one run held besides its scalars: hparams, and what was left out."""

    hparams: dict = field(default_factory=dict)
    others: dict[str, tuple[int, str]] = field(default_factory=dict)  # kind -> (tags, a tag)
    _seen: set = field(default_factory=set)

    def other(self, kind: str, tag: str) -> None:
        if (kind, tag) in self._seen:
            return
        self._seen.add((kind, tag))
        n, first = self.others.get(kind, (0, tag))
        self.others[kind] = (n + 1, first)

    def notes(self, where: str) -> list[str]:
        return [
            f"{where}: {n:,} {kind} tag{'s' if n > 1 else ''} not imported (only scalars are), "
            f"e.g. {first[:80]!r}"
            for kind, (n, first) in sorted(self.others.items())
        ]

    def rows(self, records: Iterable[bytes]) -> Iterator[tuple[str, int, float, float]]:
        """(tag, step, value, wall_time) of every scalar in ``records``: ``simple_value``
        summaries, and tensors of the scalars plugin (torch's ``new_style``, TF 2)."""
        from google.protobuf.message import DecodeError

        parse = event_pb2.Event.FromString
        for data in records:
            try:
                ev = parse(data)
            except DecodeError:  # a frame whose checksum holds but is no Event: noted, skipped
                self.other("record that is not an Event", f"{len(data)} bytes")
                continue
            if ev.WhichOneof("what") != "summary":
                if ev.HasField("graph_def") or ev.HasField("meta_graph_def"):
                    self.other("graph", "graph")
                continue
            step, wall = ev.step, ev.wall_time
            for v in ev.summary.value:
                kind = v.WhichOneof("value")
                if kind == "simple_value":
                    yield v.tag, step, v.simple_value, wall
                    continue
                plugin = v.metadata.plugin_data.plugin_name
                if plugin == "hparams":
                    self._hparams(v.metadata.plugin_data.content)
                elif kind == "tensor" and plugin in ("scalars", ""):
                    value = _tensor_scalar(v.tensor)
                    if value is not None:
                        yield v.tag, step, value, wall
                    else:
                        self.other("tensor (not one number)", v.tag)
                elif plugin in NON_SCALAR_PLUGINS:
                    self.other(NON_SCALAR_PLUGINS[plugin], v.tag)
                else:
                    self.other(KINDS.get(kind or "", kind or "empty"), v.tag)

    def _hparams(self, content: bytes) -> None:
        from tensorboard.plugins.hparams import plugin_data_pb2

        data = plugin_data_pb2.HParamsPluginData.FromString(content)
        if data.WhichOneof("data") != "session_start_info":
            return
        for name, value in data.session_start_info.hparams.items():
            kind = value.WhichOneof("kind")
            if kind == "number_value":
                number = value.number_value
                if math.isfinite(number):
                    self.hparams[name] = int(number) if number.is_integer() else number
            elif kind == "string_value":
                self.hparams[name] = value.string_value
            elif kind == "bool_value":
                self.hparams[name] = value.bool_value


def _tensor_scalar(tensor) -> float | None:
    """The one number a scalar tensor holds (None: not a single number)."""
    if len(tensor.tensor_shape.dim) > 0 and any(d.size != 1 for d in tensor.tensor_shape.dim):
        return None
    for name in ("float_val", "double_val", "int_val", "int64_val", "half_val"):
        values = getattr(tensor, name)
        if len(values) == 1 and name != "half_val":
            return float(values[0])
    try:
        from tensorboard.util import tensor_util

        array = tensor_util.make_ndarray(tensor)
    except Exception:  # a dtype make_ndarray does not know: not a number we can read
        return None
    if array.size != 1 or array.dtype.kind not in "fiub":
        return None
    return float(array.reshape(-1)[0])


def event_files(folder: Path) -> list[Path]:
    """The event files directly in ``folder``, in the order they were written (by name)."""
    return sorted(p for p in folder.glob(EVENT_GLOB) if p.is_file())
