"""MCAP recording under the ros2 profile, without rosbag2 (core: no ``rclpy.init`` needed).

What rosbag2 would write, and what Foxglove, ``mcap_ros2`` and ``rosbags`` read:

* one schema per message type, encoding ``ros2msg``, name ``pkg/msg/Type``, data the complete
  definition: the type's ``.msg`` text, then every dependency (depth first, each once) after a
  line of 80 ``=`` and a line ``MSG: pkg/msg/Dep``. The ``.msg`` files come from
  ``share/<pkg>/msg/`` of the ament prefixes (``AMENT_PREFIX_PATH``, then the venv);
* one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` in
  rosbag2's (Jazzy) YAML form;
* messages as the raw CDR bytes a ``raw=True`` subscription delivers; log and publish time are
  sim time (the caller passes them; :func:`header_stamp_ns` reads a header stamp out of CDR);
* at close, the run's summary (if given) as a metadata record ``summary`` (key ``json``, and
  key ``runner``: the summary's ``runner``, ``headless`` or ``ros-<layout>``, the one thing that
  tells a headless recording from a ROS one) and as an attachment ``summary.json``.

A crash loses little: messages go into chunks that are closed and handed to the operating
system (flushed, not fsynced: a killed process loses nothing it has written, a power cut may)
when they reach ``chunk_size`` bytes or when their oldest message is ``flush_period_s`` old.
A killed recorder leaves a file without summary and index whose complete chunks
:func:`recover` copies into a valid MCAP file.
"""

from __future__ import annotations

import io
import json
import mmap
import os
import re
import struct
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Callable, Dict, Iterable, List, Optional, Sequence, Union

import yaml
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer
from rosidl_adapter.parser import PRIMITIVE_TYPES, InvalidSpecification, InvalidValue, parse_message_string

SEPARATOR = '=' * 80
SUMMARY_NAME = 'summary'
SUMMARY_ATTACHMENT = 'summary.json'
RUNNER_KEY = 'runner'

_PRIMITIVES = frozenset(PRIMITIVE_TYPES)
_TIME_TYPE = 'builtin_interfaces/msg/Time'
_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$')


class RecorderError(RuntimeError):
    """A message definition cannot be found, or the recorder is used after close."""


def normalize_type(type_name: str) -> str:
    """``'std_msgs/Header'`` or ``'std_msgs/msg/Header'`` -> ``'std_msgs/msg/Header'``."""
    m = _TYPE_RE.match(type_name)
    if not m:
        raise ValueError(f'type_name: not a message type name, got {type_name!r}')
    return f'{m.group(1)}/msg/{m.group(2)}'


def share_dirs() -> List[Path]:
    """Where ``share/<pkg>/msg/*.msg`` are looked up: every ament prefix, then ``sys.prefix``."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    out = []
    for p in prefixes:
        d = Path(p) / 'share'
        if d.is_dir() and d not in out:
            out.append(d)
    return out


class DefinitionSource:
    """Finds ``.msg`` files and builds complete ``ros2msg`` definitions (cached)."""

    def __init__(self, search_dirs: Optional[Sequence[Union[str, Path]]] = None) -> None:
        self._dirs = [Path(d) for d in search_dirs] if search_dirs is not None else share_dirs()
        self._text: Dict[str, str] = {}
        self._full: Dict[str, str] = {}
        self._fields: Dict[str, List[tuple]] = {}

    def msg_text(self, type_name: str) -> str:
        """The ``.msg`` text of one type, as installed."""
        t = normalize_type(type_name)
        if t not in self._text:
            pkg, _, name = t.split('/')
            for d in self._dirs:
                f = d / pkg / 'msg' / f'{name}.msg'
                if f.is_file():
                    self._text[t] = f.read_text(encoding='utf-8')
                    break
            else:
                raise RecorderError(f'no definition of {t} under {[str(d) for d in self._dirs]}')
        return self._text[t]

    def fields(self, type_name: str) -> List[tuple]:
        """``(base type, is_array, name)`` of every field (constants skipped); types qualified.

        Parsed by ``rosidl_adapter.parser``, the parser of the ROS 2 interface generators.
        """
        t = normalize_type(type_name)
        if t not in self._fields:
            pkg, _, name = t.split('/')
            try:
                spec = parse_message_string(pkg, name, self.msg_text(t))
            except (InvalidSpecification, InvalidValue, TypeError, ValueError, NameError) as exc:
                raise RecorderError(f'{t}: cannot parse its definition: {exc}') from exc
            self._fields[t] = [(f.type.type if f.type.is_primitive_type() else f'{f.type.pkg_name}/msg/{f.type.type}',
                                f.type.is_array, f.name) for f in spec.fields]
        return self._fields[t]

    def dependencies(self, type_name: str) -> List[str]:
        """Every message type ``type_name`` depends on, depth first, each once."""
        order: List[str] = []
        root = normalize_type(type_name)

        def visit(t: str) -> None:
            for base, _, _ in self.fields(t):
                if base in _PRIMITIVES or base == root or base in order:
                    continue
                order.append(base)
                visit(base)

        visit(root)
        return order

    def full_definition(self, type_name: str) -> str:
        """The complete definition as rosbag2 stores it (schema data of the ros2msg encoding)."""
        t = normalize_type(type_name)
        if t not in self._full:
            parts = [self.msg_text(t).rstrip('\n')]
            for dep in self.dependencies(t):
                parts.append(f'{SEPARATOR}\nMSG: {dep}\n{self.msg_text(dep).rstrip(chr(10))}')
            self._full[t] = '\n'.join(parts) + '\n'
        return self._full[t]

    def starts_with_time(self, type_name: str) -> bool:
        """True when the first field (recursively) is a ``builtin_interfaces/Time`` stamp
        (std_msgs/Header, anything with a header first, rosgraph_msgs/Clock)."""
        t = normalize_type(type_name)
        for _ in range(8):
            if t == _TIME_TYPE:
                return True
            f = self.fields(t)
            if not f or f[0][1] or f[0][0] in _PRIMITIVES:
                return False
            t = f[0][0]
        return False


def header_stamp_ns(data: bytes) -> Optional[int]:
    """Sim time [ns] of a CDR message whose first field is a ``builtin_interfaces/Time``.

    CDR: a 4-byte encapsulation header (``00 01`` little endian, ``00 00`` big endian), then
    ``int32 sec``, ``uint32 nanosec``. ``None`` if the bytes are too short or not CDR.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    sec, nanosec = struct.unpack('<iI' if data[1] == 1 else '>iI', bytes(data[4:12]))
    if nanosec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nanosec


def marker_array_stamp_ns(data: bytes) -> Optional[int]:
    """Stamp [ns] of the first marker of a CDR ``visualization_msgs/MarkerArray`` (None if empty)."""
    if len(data) < 16 or data[0] != 0 or data[1] not in (0, 1):
        return None
    count = struct.unpack('<I' if data[1] == 1 else '>I', bytes(data[4:8]))[0]
    return header_stamp_ns(bytes(data[:4]) + bytes(data[8:16])) if count else None


class SimTimeReader:
    """Sim time [ns] of a recorded message, from the message itself where it says.

    In order: a leading stamp (Header, anything with a header first, Clock); the first
    marker's stamp of a MarkerArray; the ``step`` in the preamble of this system's
    Float64MultiArray topics (truth, measurements, T-GC packets, estimates) times
    ``period_ns``. Otherwise ``None`` (the caller falls back to the latest ``/clock``): across
    topics, DDS and the executor do not keep order, so "latest clock" alone would log a
    late packet of step k at step k+1.
    """

    def __init__(self, definitions: DefinitionSource, period_ns: int) -> None:
        from mtt_msgs_py import convert, topics
        from mtt_msgs_py.cdr import Template
        from mtt_msgs_py.types import MEAS_DIM, STATE_DIM
        self._defs = definitions
        self._period = int(period_ns)
        self._kind: Dict[str, tuple] = {}
        kinds = {topics.TRUTH: (convert.TRUTH_LABELS, convert.TRUTH_PREAMBLE, (1 + STATE_DIM,)),
                 topics.MEASUREMENTS: (convert.MEASUREMENT_LABELS, convert.MEASUREMENT_PREAMBLE, (MEAS_DIM,)),
                 topics.TGC: (convert.TGC_LABELS, convert.TGC_PREAMBLE, (convert.GM_COLUMNS,)),
                 topics.ESTIMATE: (convert.ESTIMATE_LABELS, convert.ESTIMATE_PREAMBLE, (convert.GM_COLUMNS,))}
        self._step_index = {t: pre.index('step') for t, (_, pre, _) in kinds.items()}
        # the usual layout of each payload is recognised without a full decode
        self._templates = {t: Template(labels, trailing, len(pre)) for t, (labels, pre, trailing) in kinds.items()}

    def _classify(self, topic: str, type_name: str) -> tuple:
        from mtt_msgs_py import topics
        t = normalize_type(type_name)
        if self._defs.starts_with_time(t):
            return ('stamp',)
        if t == 'visualization_msgs/msg/MarkerArray':
            return ('markers',)
        if t == topics.TYPE_FLOAT64_MULTI_ARRAY:
            key = topic if topic in self._step_index else topic.rsplit('/', 1)[-1]
            if key in self._step_index and (topic == topics.TRUTH or topic.count('/') == 2):
                return ('preamble', self._step_index[key], self._templates[key])
        return ('none',)

    def __call__(self, topic: str, type_name: str, data: bytes) -> Optional[int]:
        kind = self._kind.get(topic)
        if kind is None:
            kind = self._kind[topic] = self._classify(topic, type_name)
        if kind[0] == 'stamp':
            return header_stamp_ns(data)
        if kind[0] == 'markers':
            return marker_array_stamp_ns(data)
        if kind[0] == 'preamble':
            hit = kind[2].match(data) if type(data) is bytes else None
            if hit is not None:
                values = hit[1]
            else:
                from mtt_msgs_py.cdr import decode
                from mtt_msgs_py.errors import DecodeError
                try:
                    values = decode(data)[1]  # a view: no message objects, no copy
                except DecodeError:  # garbage bytes: fall back to the clock
                    return None
            if len(values) <= kind[1]:
                return None
            step = float(values[kind[1]])
            if not (0 <= step < 2 ** 63 and step == int(step) and step * self._period < 2 ** 63):
                return None
            return int(step) * self._period
        return None


def qos_yaml(profiles: Iterable[dict]) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML for a list of profile dicts
    (see :func:`mtt_msgs_py.qos.to_rosbag2_dict`)."""
    return yaml.safe_dump(list(profiles), default_flow_style=False, sort_keys=False)


class McapRecorder:
    """Writes a ros2-profile MCAP file.

    Parameters
    ----------
    output : path or binary stream
        The file to write (its folder is created).
    definitions : DefinitionSource, optional
        Where message definitions come from.
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunk_size : int
        A chunk is closed (and the file flushed) once it holds this many bytes [bytes].
    flush_period_s : float or None
        A chunk is also closed once its oldest message is this old [s, wall clock], checked at
        every :meth:`write` and :meth:`flush_if_due` (call it on a timer, so that a quiet
        recording does not hold messages back). A killed process so loses at most the messages
        of the last ``flush_period_s`` (plus the interval of those checks). ``None``: size only.
    clock : callable
        Wall clock [s] for ``flush_period_s`` (``time.monotonic``).

    Attributes
    ----------
    message_count : int
        Messages written so far.
    flushed_count : int
        Messages in closed chunks handed to the operating system: what a crash cannot lose.
    """

    def __init__(self, output: Union[str, Path, BinaryIO], definitions: Optional[DefinitionSource] = None,
                 compression: str = 'zstd', chunk_size: int = 1 << 20,
                 flush_period_s: Optional[float] = 0.5, clock: Callable[[], float] = time.monotonic) -> None:
        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}
        if compression not in comp:
            raise ValueError(f'compression: expected one of {sorted(comp)}, got {compression!r}')
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise ValueError(f'chunk_size: must be a positive integer [bytes], got {chunk_size!r}')
        if flush_period_s is not None and not (isinstance(flush_period_s, (int, float))
                                               and 0 < flush_period_s < float('inf')):
            raise ValueError(f'flush_period_s: must be a positive number of seconds or None, got {flush_period_s!r}')
        if isinstance(output, (str, Path)):
            path = Path(output)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._stream: BinaryIO = open(path, 'wb')
            self._owns = True
            self.path: Optional[Path] = path
        else:
            self._stream, self._owns, self.path = output, False, None
        self._defs = definitions or DefinitionSource()
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=comp[compression])
        self._writer.start(profile=Profile.ROS2, library='mtt_recorder.mcap_recorder')
        self._stream.flush()  # a recorder killed before its first chunk still leaves an MCAP file
        self._schemas: Dict[str, int] = {}
        self._channels: Dict[str, int] = {}
        self._types: Dict[str, str] = {}
        self._sequence: Dict[str, int] = {}
        self.counts: Dict[str, int] = {}
        self._summary: Optional[str] = None
        self._closed = False
        self.flush_period_s = None if flush_period_s is None else float(flush_period_s)
        self._clock = clock
        self.message_count = 0
        self.flushed_count = 0
        self._oldest_pending: Optional[float] = None  # clock() at the first message not yet flushed
        self._written = self._stream.tell()

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise RecorderError('recorder: already closed')

    def has_channel(self, topic: str) -> bool:
        return topic in self._channels

    def topic_type(self, topic: str) -> str:
        return self._types[topic]

    def add_channel(self, topic: str, type_name: str,
                    offered_qos: Optional[Iterable[dict]] = None) -> int:
        """Register ``topic`` of type ``type_name`` (schema on first use); returns the channel id.

        ``offered_qos`` is a list of rosbag2 profile dicts (the publishers' offered QoS).
        """
        self._check_open()
        t = normalize_type(type_name)
        if topic in self._channels:
            if self._types[topic] != t:
                raise ValueError(f'topic: {topic} already registered with type {self._types[topic]}, not {t}')
            return self._channels[topic]
        if t not in self._schemas:
            self._schemas[t] = self._writer.register_schema(
                name=t, encoding=SchemaEncoding.ROS2, data=self._defs.full_definition(t).encode('utf-8'))
        metadata = {'offered_qos_profiles': qos_yaml(offered_qos or [])}
        cid = self._writer.register_channel(topic=topic, message_encoding=MessageEncoding.CDR,
                                            schema_id=self._schemas[t], metadata=metadata)
        self._channels[topic], self._types[topic] = cid, t
        self._sequence[topic] = 0
        self.counts[topic] = 0
        if self._stream.tell() != self._written:  # a full chunk closed by the registration
            self._stream.flush()
            self._flushed()
        return cid

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """Append one CDR message on a registered ``topic`` (times: sim time [ns])."""
        self._check_open()
        cid = self._channels[topic]
        seq = self._sequence[topic]
        self._writer.add_message(channel_id=cid, log_time=int(log_time_ns), data=bytes(data),
                                 publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                                 sequence=seq)
        self._sequence[topic] = seq + 1
        self.counts[topic] += 1
        self.message_count += 1
        if self._stream.tell() != self._written:
            # the writer closed a chunk (chunk_size reached) with this message in it
            self._stream.flush()
            self._flushed()
        elif self._oldest_pending is None:
            self._oldest_pending = self._clock()
        else:
            self.flush_if_due()

    def _flushed(self) -> None:
        self._written = self._stream.tell()
        self.flushed_count = self.message_count
        self._oldest_pending = None

    def flush(self) -> None:
        """Close the chunk in progress and hand everything written to the operating system."""
        self._check_open()
        if self.flushed_count == self.message_count:
            return
        self._writer.flush()
        self._flushed()

    def flush_if_due(self) -> bool:
        """:meth:`flush` if the oldest unflushed message is ``flush_period_s`` old; True if it did."""
        if (self._closed or self._oldest_pending is None or self.flush_period_s is None
                or self._clock() - self._oldest_pending < self.flush_period_s):
            return False
        self.flush()
        return True

    def write_message(self, topic: str, msg: object, log_time_ns: int,
                      type_name: Optional[str] = None) -> None:
        """Serialize a Python ROS message and append it (registers the channel if needed)."""
        from rclpy.serialization import serialize_message  # no rclpy.init needed
        if topic not in self._channels:
            cls = type(msg)
            from mtt_msgs_py import qos
            try:
                offered = [qos.to_rosbag2_dict(qos.qos_for_topic(topic))]
            except ValueError:
                offered = []
            self.add_channel(topic, type_name or f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}', offered)
        self.write(topic, serialize_message(msg), log_time_ns)

    def attach_summary(self, summary: Union[dict, str]) -> None:
        """Keep the run's summary JSON; written at :meth:`close` (metadata + attachment)."""
        self._check_open()
        text = summary if isinstance(summary, str) else json.dumps(summary, allow_nan=False)
        json.loads(text)  # must be valid JSON
        self._summary = text

    def close(self, log_time_ns: int = 0) -> None:
        """Write the summary (if any), the index and footer; idempotent."""
        if self._closed:
            return
        if self._summary is not None:
            self._writer.add_metadata(SUMMARY_NAME, summary_metadata(self._summary))
            self._writer.add_attachment(create_time=int(log_time_ns), log_time=int(log_time_ns),
                                        name=SUMMARY_ATTACHMENT, media_type='application/json',
                                        data=self._summary.encode('utf-8'))
        self._writer.finish()
        self._closed = True
        if self._owns:
            self._stream.close()

    def __enter__(self) -> 'McapRecorder':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def summary_metadata(text: str) -> Dict[str, str]:
    """The ``summary`` metadata record of a summary JSON: ``json``, and ``runner`` if it names one."""
    record = {'json': text}
    parsed = json.loads(text)
    runner = parsed.get(RUNNER_KEY) if isinstance(parsed, dict) else None
    if isinstance(runner, str):
        record[RUNNER_KEY] = runner
    return record


def read_runner(path: Union[str, Path]) -> Optional[str]:
    """Which runner wrote the recording (the ``summary`` metadata's ``runner``), or None."""
    with open(path, 'rb') as f:
        for md in make_reader(f).iter_metadata():
            if md.name == SUMMARY_NAME and RUNNER_KEY in md.metadata:
                return md.metadata[RUNNER_KEY]
    return None


def read_summary(path: Union[str, Path]) -> Optional[dict]:
    """The summary JSON stored in an MCAP file (metadata ``summary``, else the attachment)."""
    with open(path, 'rb') as f:
        reader = make_reader(f)
        for md in reader.iter_metadata():
            if md.name == SUMMARY_NAME and 'json' in md.metadata:
                return json.loads(md.metadata['json'])
        f.seek(0)
        reader = make_reader(f)
        for att in reader.iter_attachments():
            if att.name == SUMMARY_ATTACHMENT:
                return json.loads(att.data.decode('utf-8'))
    return None


def add_summary(path: Union[str, Path], summary: Union[dict, str]) -> None:
    """Store ``summary`` in a finished MCAP file (rewrites it: MCAP has no append).

    For the orchestrator, after the recorder has stopped. An earlier summary is replaced.
    """
    path = Path(path)
    text = summary if isinstance(summary, str) else json.dumps(summary, allow_nan=False)
    json.loads(text)
    tmp = path.with_suffix(path.suffix + '.tmp')
    try:
        with open(path, 'rb') as f, open(tmp, 'wb') as dst:
            reader = make_reader(f)
            out = Writer(dst, compression=CompressionType.ZSTD)
            header = reader.get_header()
            out.start(profile=header.profile or Profile.ROS2, library=header.library or 'mtt_recorder.mcap_recorder')
            schema_ids: Dict[int, int] = {}
            channel_ids: Dict[int, int] = {}
            summary_rec = reader.get_summary()
            if summary_rec is not None:
                for sid, s in sorted(summary_rec.schemas.items()):
                    schema_ids[sid] = out.register_schema(s.name, s.encoding, s.data)
                for cid, c in sorted(summary_rec.channels.items()):
                    channel_ids[cid] = out.register_channel(c.topic, c.message_encoding,
                                                            schema_ids.get(c.schema_id, 0), dict(c.metadata))
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if schema is not None and schema.id not in schema_ids:
                    schema_ids[schema.id] = out.register_schema(schema.name, schema.encoding, schema.data)
                if channel.id not in channel_ids:
                    channel_ids[channel.id] = out.register_channel(
                        channel.topic, channel.message_encoding,
                        schema_ids.get(channel.schema_id, 0), dict(channel.metadata))
                out.add_message(channel_ids[channel.id], message.log_time, message.data,
                                message.publish_time, message.sequence)
            f.seek(0)
            for md in make_reader(f).iter_metadata():
                if md.name != SUMMARY_NAME:
                    out.add_metadata(md.name, dict(md.metadata))
            f.seek(0)
            for att in make_reader(f).iter_attachments():
                if att.name != SUMMARY_ATTACHMENT:
                    out.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)
            out.add_metadata(SUMMARY_NAME, summary_metadata(text))
            out.add_attachment(0, 0, SUMMARY_ATTACHMENT, 'application/json', text.encode('utf-8'))
            out.finish()
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover` found in a recording.

    Attributes
    ----------
    complete : bool
        The source ended with its data-end record: it was finished, nothing was lost.
    chunks, messages : int
        Complete chunks read, and the messages copied (with their schemas and channels).
    metadata, attachments : int
        Metadata and attachment records copied.
    valid_bytes, total_bytes : int
        Where the last complete record of the data section ends, and the size of the source.
    stopped : str
        Why reading stopped: ``'data end'``, or what was wrong with the tail.
    """

    complete: bool
    chunks: int
    messages: int
    metadata: int
    attachments: int
    valid_bytes: int
    total_bytes: int
    stopped: str


def recover(source: Union[str, Path], output: Union[str, Path]) -> Recovery:
    """Write a valid MCAP file (summary, chunk and message indexes) from every complete record
    of ``source``, a recording that may be truncated (its writer killed) or end in garbage.

    The data section is read record by record (opcode, length, body): a record whose length
    runs past the end of the file, a chunk that does not decompress or fails its CRC, or a
    record that does not parse ends the reading, and everything before it is kept: schemas,
    channels and messages in their order (inside chunks or not), metadata and attachments,
    written zstd-chunked. A finished file gives a copy with the same messages. ``output`` is
    written next to itself and renamed into place, so it is never left half written.

    Raises
    ------
    ValueError
        If ``source`` does not start with the MCAP magic, or ``output`` is ``source``.
    OSError
        If a file cannot be read or written.
    """
    source, output = Path(source), Path(output)
    if output.exists() and source.resolve() == output.resolve():
        raise ValueError(f'output: must differ from the source {str(source)!r}')
    tmp = output.with_name(output.name + '.tmp')
    output.parent.mkdir(parents=True, exist_ok=True)
    try:
        with open(source, 'rb') as f, open(tmp, 'wb') as dst:
            total = os.fstat(f.fileno()).st_size
            if total < len(MCAP_MAGIC) or f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise ValueError(f'source: {str(source)!r} is not an MCAP file (bad magic bytes)')
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
                report = _copy_records(data, total, Writer(dst, compression=CompressionType.ZSTD))
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, output)
    return report


MCAP_MAGIC = b'\x89MCAP0\r\n'


def _copy_records(data: mmap.mmap, total: int, out: Writer) -> Recovery:
    """The loop of :func:`recover`: every complete record of ``data`` into ``out``."""
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
    from mcap.stream_reader import breakup_chunk

    parsers = {Opcode.HEADER: Header, Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.CHUNK: Chunk,
               Opcode.METADATA: Metadata, Opcode.ATTACHMENT: Attachment}
    schemas: Dict[int, int] = {}
    channels: Dict[int, int] = {}
    counts = {'chunks': 0, 'messages': 0, 'metadata': 0, 'attachments': 0}
    started = False

    def start(header: Optional[Header]) -> None:
        nonlocal started
        if not started:
            out.start(profile=header.profile if header else Profile.ROS2,
                      library=header.library if header else 'mtt_recorder.mcap_recorder')
            started = True

    def copy(r: object) -> None:
        start(None)
        if isinstance(r, Schema) and r.id not in schemas:
            schemas[r.id] = out.register_schema(r.name, r.encoding, r.data)
        elif isinstance(r, Channel) and r.id not in channels:
            channels[r.id] = out.register_channel(r.topic, r.message_encoding, schemas.get(r.schema_id, 0),
                                                  dict(r.metadata))
        elif isinstance(r, Message) and r.channel_id in channels:
            out.add_message(channels[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
            counts['messages'] += 1
        elif isinstance(r, Metadata):
            out.add_metadata(r.name, dict(r.metadata))
            counts['metadata'] += 1
        elif isinstance(r, Attachment):
            out.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
            counts['attachments'] += 1

    pos, complete, stopped = len(MCAP_MAGIC), False, 'end of file'
    while pos < total:
        if pos + 9 > total:
            stopped = f'truncated record header at byte {pos}'
            break
        opcode, length = struct.unpack_from('<BQ', data, pos)
        if length > total - pos - 9:
            stopped = f'truncated record (opcode 0x{opcode:02x}, {length} bytes) at byte {pos}'
            break
        if opcode == Opcode.DATA_END:
            complete, stopped = True, 'data end'
            pos += 9 + length
            break
        try:
            stream = ReadDataStream(io.BytesIO(data[pos + 9:pos + 9 + length]))
            if opcode == Opcode.MESSAGE:
                record = Message.read(stream, length)
            elif opcode in parsers:
                record = parsers[opcode].read(stream)
            else:
                record = None  # indexes, statistics, unknown records: rebuilt or not needed
            # a chunk is decompressed and checked whole before any of it is copied
            inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else None
        except Exception as exc:  # noqa: BLE001 - anything unreadable ends the data here
            stopped = f'unreadable record (opcode 0x{opcode:02x}) at byte {pos}: {type(exc).__name__}: {exc}'
            break
        if isinstance(record, Header):
            start(record)
        elif inner is not None:
            for r in inner:
                copy(r)
            counts['chunks'] += 1
        elif record is not None:
            copy(record)
        pos += 9 + length
    start(None)
    out.finish()
    return Recovery(complete=complete, valid_bytes=pos, total_bytes=total, stopped=stopped, **counts)


__all__ = ['SEPARATOR', 'SUMMARY_NAME', 'SUMMARY_ATTACHMENT', 'RUNNER_KEY', 'RecorderError', 'normalize_type',
           'share_dirs', 'DefinitionSource', 'header_stamp_ns', 'marker_array_stamp_ns',
           'SimTimeReader', 'qos_yaml', 'McapRecorder',
           'summary_metadata', 'read_runner', 'read_summary', 'add_summary', 'Recovery', 'recover']
