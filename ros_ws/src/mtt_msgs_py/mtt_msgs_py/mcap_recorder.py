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
"""

from __future__ import annotations

import json
import os
import re
import struct
import sys
from pathlib import Path
from typing import BinaryIO, Dict, Iterable, List, Optional, Sequence, Union

import yaml
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer

SEPARATOR = '=' * 80
SUMMARY_NAME = 'summary'
SUMMARY_ATTACHMENT = 'summary.json'
RUNNER_KEY = 'runner'

_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})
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
        """``(base type, is_array, name)`` of every field (constants skipped); types qualified."""
        t = normalize_type(type_name)
        pkg = t.split('/')[0]
        out = []
        for line in self.msg_text(t).splitlines():
            line = line.split('#', 1)[0].strip()
            if not line:
                continue
            parts = line.split(None, 1)
            if len(parts) < 2:
                continue
            ftype, rest = parts
            name = re.split(r'[\s=]', rest.strip(), maxsplit=1)[0]
            if '=' in rest.split(None, 1)[0] or re.match(r'^[A-Z][A-Z0-9_]*\s*=', rest):
                continue  # constant
            is_array = '[' in ftype
            base = re.sub(r'\[.*\]$', '', ftype)
            base = re.sub(r'<=\d+$', '', base)
            if base not in _PRIMITIVES:
                base = normalize_type(base if '/' in base else f'{pkg}/{base}')
            out.append((base, is_array, name))
        return out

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
        from . import convert, topics
        from .cdr import Template
        from .types import MEAS_DIM, STATE_DIM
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
        from . import topics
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
                from .cdr import decode
                from .errors import DecodeError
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
        Chunk size [bytes]; smaller chunks lose less if the process is killed.
    """

    def __init__(self, output: Union[str, Path, BinaryIO], definitions: Optional[DefinitionSource] = None,
                 compression: str = 'zstd', chunk_size: int = 1 << 20) -> None:
        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}
        if compression not in comp:
            raise ValueError(f'compression: expected one of {sorted(comp)}, got {compression!r}')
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
        self._writer.start(profile=Profile.ROS2, library='mtt_msgs_py.mcap_recorder')
        self._schemas: Dict[str, int] = {}
        self._channels: Dict[str, int] = {}
        self._types: Dict[str, str] = {}
        self._sequence: Dict[str, int] = {}
        self.counts: Dict[str, int] = {}
        self._summary: Optional[str] = None
        self._closed = False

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

    def write_message(self, topic: str, msg: object, log_time_ns: int,
                      type_name: Optional[str] = None) -> None:
        """Serialize a Python ROS message and append it (registers the channel if needed)."""
        from rclpy.serialization import serialize_message  # no rclpy.init needed
        if topic not in self._channels:
            cls = type(msg)
            from . import qos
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
            out.start(profile=header.profile or Profile.ROS2, library=header.library or 'mtt_msgs_py')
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


__all__ = ['SEPARATOR', 'SUMMARY_NAME', 'SUMMARY_ATTACHMENT', 'RUNNER_KEY', 'RecorderError', 'normalize_type',
           'share_dirs', 'DefinitionSource', 'header_stamp_ns', 'marker_array_stamp_ns',
           'SimTimeReader', 'qos_yaml', 'McapRecorder',
           'summary_metadata', 'read_runner', 'read_summary', 'add_summary']
