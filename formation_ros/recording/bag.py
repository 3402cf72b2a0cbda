"""MCAP files as rosbag2 writes them: profile ``ros2``, ``ros2msg`` schemas, ``cdr`` messages.

No rclpy here: message definitions come from the ``.msg`` files installed under
``<prefix>/share/<package>/msg`` (every ament prefix, then this interpreter's prefix),
messages stay the serialized CDR bytes they arrived as.

What a file holds (see the README, "What is inside the file"):

- one schema per message type, named ``pkg/msg/Type``, encoding ``ros2msg``: the type's
  ``.msg`` file, then each dependency after a line of 80 ``=`` and ``MSG: pkg/Type``, the
  name as the fields write it (``std_msgs/Header``): rosbag2's LocalMessageDefinitionSource;
- one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles``
  (rosbag2's YAML list) and ``topic_type_hash`` (``RIHS01_...``, empty when unknown);
- messages with the log time (receive time) and publish time (the DDS source timestamp)
  the caller gives, in ns;
- the ``rosbag2`` metadata record (``serialized_metadata``: the bag's metadata as rosbag2
  serialises it, version 9, with ``ros_distro``), written at the start and again, complete,
  at the end, as rosbag2's MCAP storage plugin does;
- an attachment ``scenario.yaml`` (the scenario file of the run) and a metadata record
  ``formation_ros`` (package version, scenario path, mode, ...);
- zstd-compressed chunks, the summary and indexes once the file is finished.
"""
from __future__ import annotations

import os
import re
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from ..core.stamps import NS, split_ns

__all__ = [
    "BagError", "message_definition", "type_hash", "leading_stamp", "rosbag2_metadata",
    "BagWriter", "BagMessage", "BagContents", "read_bag", "recover", "qos_yaml", "ROS_DISTRO",
]

SEPARATOR = "=" * 80
SCENARIO_ATTACHMENT = "scenario.yaml"
METADATA_NAME = "formation_ros"
RECOVERED = "formation_ros_recovered"  # metadata of a file recover wrote from an unfinished or damaged one
ROSBAG2_METADATA = "rosbag2"  # the record rosbag2's MCAP plugin reads back (ros2 bag info)
ROSBAG2_METADATA_VERSION = 9  # rosbag2_storage::BagMetadata::version in jazzy
#: The distribution recorded in the metadata: ROS_DISTRO when set, else the one the
#: ROS 2 packages here are built for (PyPI's ros-jazzy-*).
ROS_DISTRO = os.environ.get("ROS_DISTRO") or "jazzy"
_TIME_MAX = 9223372036854775807  # std::chrono::nanoseconds::max(): rosbag2's "no message yet"


class BagError(ValueError):
    """A bag that cannot be read or written: one line naming the file and the reason."""


def _share_dirs() -> list[Path]:
    dirs = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    dirs.append(Path(sys.prefix) / "share")
    return dirs


def _msg_file(type_name: str) -> Path:
    pkg, kind, name = _split(type_name)
    for share in _share_dirs():
        p = share / pkg / kind / f"{name}.msg"
        if p.is_file():
            return p
    raise BagError(f"no definition found for {type_name} (looked for {pkg}/{kind}/{name}.msg "
                   f"under {', '.join(str(d) for d in _share_dirs())})")


def _split(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    raise BagError(f"not a ROS message type name: {type_name!r} (expected pkg/msg/Type)")


# rosbag2's LocalMessageDefinitionSource (rosbag2_cpp, jazzy): the field types of a
# ``.msg`` text are found with this expression, the primitive ones dropped, a bare name
# prefixed with the package, and every name kept as written ("std_msgs/Header").
MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
ROSBAG2_PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string",
}


def _dependencies(text: str, pkg: str) -> list[str]:
    """The non-primitive field types of a ``.msg`` text, named as rosbag2 names them
    (``pkg/Type``, as written in the field; a bare ``Type`` is of the same package),
    sorted as rosbag2's ``std::set`` keeps them."""
    deps = set()
    for m in MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in ROSBAG2_PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{pkg}/{t}")
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` exactly as rosbag2 (jazzy)
    stores it: the type's ``.msg`` file as installed, then, depth first and each type once,
    every dependency as ``"\n" + "=" * 80 + "\nMSG: pkg/Type\n"`` + its ``.msg`` file.
    The ``MSG:`` names are the ones the fields use (``std_msgs/Header``), which is what
    Foxglove's parser looks them up by."""
    pkg, kind, name = _split(type_name)
    seen: set[str] = set()

    def text_of(t: str) -> str:
        return _msg_file(t).read_text()

    def append(t: str, depth: int = 50) -> str:
        if depth <= 0:
            raise BagError(f"the definition of {type_name} nests too deeply")
        text = text_of(t)
        out = text
        for dep in _dependencies(text, t.split("/")[0]):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{SEPARATOR}\nMSG: {dep}\n" + append(dep, depth - 1)
        return out

    return append(f"{pkg}/{kind}/{name}")


def type_hash(type_name: str) -> str:
    """The type's hash (``RIHS01_...``, REP 2011) from the type description installed beside
    its ``.msg`` file (``<Type>.json``), "" when there is none."""
    import json

    pkg, kind, name = _split(type_name)
    full = f"{pkg}/{kind}/{name}"
    for share in _share_dirs():
        p = share / pkg / kind / f"{name}.json"
        if p.is_file():
            try:
                hashes = json.loads(p.read_text()).get("type_hashes", [])
            except (OSError, ValueError):
                return ""
            return next((h.get("hash_string", "") for h in hashes if h.get("type_name") == full), "")
    return ""


def leading_stamp(data: bytes, fallback: int) -> int:
    """The stamp (ns) at the start of a CDR message whose first field is a
    ``builtin_interfaces/Time`` or a ``std_msgs/Header`` (``rosgraph_msgs/Clock``,
    ``nav_msgs/Odometry``, ...), read from the serialized bytes; ``fallback`` when the
    message is too short."""
    if len(data) < 12:
        return fallback
    fmt = "<iI" if data[1] & 1 else ">iI"  # encapsulation: 0x0001 = CDR little endian
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec * NS + nsec


_INFINITE = (9223372036, 854775807)  # RMW_DURATION_INFINITE, as rosbag2 writes it


def _duration(ns: int) -> dict:
    if ns <= 0 or ns >= 9223372036854775807:
        sec, nsec = _INFINITE
        if ns == 0:
            sec, nsec = 0, 0
        return {"sec": sec, "nsec": nsec}
    sec, nsec = split_ns(ns)
    return {"sec": sec, "nsec": nsec}


def qos_yaml(profiles: list[dict]) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML for a list of publisher profiles given as
    dicts: history, depth, reliability, durability, liveliness (strings such as
    ``keep_last``, ``reliable``, ``volatile``, ``automatic``) and deadline, lifespan,
    liveliness_lease_duration (ns; 0 = unspecified, >= 2^63 - 1 = infinite)."""
    lines = []
    for p in profiles:
        lines.append(f"- history: {p['history']}")
        lines.append(f"  depth: {int(p['depth'])}")
        lines.append(f"  reliability: {p['reliability']}")
        lines.append(f"  durability: {p['durability']}")
        for key in ("deadline", "lifespan"):
            d = _duration(int(p.get(key, 0)))
            lines += [f"  {key}:", f"    sec: {d['sec']}", f"    nsec: {d['nsec']}"]
        lines.append(f"  liveliness: {p['liveliness']}")
        d = _duration(int(p.get("liveliness_lease_duration", 0)))
        lines += ["  liveliness_lease_duration:", f"    sec: {d['sec']}", f"    nsec: {d['nsec']}"]
        lines.append(f"  avoid_ros_namespace_conventions: {'true' if p.get('avoid_ros_namespace_conventions') else 'false'}")
    return "\n".join(lines) + ("\n" if lines else "")


def rosbag2_metadata(path: str | Path, topics: list[dict], starting_time: int, duration: int,
                     ros_distro: str = ROS_DISTRO, custom_data: dict | None = None) -> str:
    """The ``serialized_metadata`` of rosbag2's ``rosbag2`` metadata record: the bag's
    ``BagMetadata`` (version 9) as rosbag2_storage's YAML, for a one-file bag.

    ``topics``: one dict per topic with ``name``, ``type``, ``offered_qos_profiles`` (a list
    of profile dicts, see :func:`qos_yaml`), ``type_description_hash`` and
    ``message_count``; times in ns (``starting_time`` of the first message by log time)."""
    import yaml

    def topic(t):
        return {"topic_metadata": {"name": t["name"], "type": t["type"], "serialization_format": "cdr",
                                   "offered_qos_profiles": t.get("offered_qos_profiles") or [],
                                   "type_description_hash": t.get("type_description_hash", "")},
                "message_count": int(t["message_count"])}

    count = sum(int(t["message_count"]) for t in topics)
    name = Path(path).name
    doc = {
        "version": ROSBAG2_METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration)},
        "starting_time": {"nanoseconds_since_epoch": int(starting_time)},
        "message_count": count,
        "topics_with_message_count": [topic(t) for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [name],
        "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": int(starting_time)},
                   "duration": {"nanoseconds": int(duration)}, "message_count": count}],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ros_distro,
    }
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=False)


class BagWriter:
    """A chunked, compressed MCAP file in rosbag2's form.

    ``flush()`` ends the open chunk and pushes everything to the OS, so that after a
    SIGKILL every chunk completed before it is still readable (see :func:`recover`).
    The ``rosbag2`` metadata record is written when the file is opened (no message yet)
    and again, with every topic and count, when it is closed: rosbag2 reads the last one.
    """

    def __init__(self, path: str | Path, chunk_size: int = 1024 * 1024, compression: str = "zstd",
                 ros_distro: str = ROS_DISTRO):
        from mcap.writer import CompressionType, Writer

        from .. import __version__

        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise BagError(f"compression: must be zstd, lz4 or none (got {compression!r})")
        self.path = Path(path)
        try:
            self._file: BinaryIO = open(self.path, "wb")
        except OSError as err:
            raise BagError(f"{self.path}: cannot write ({err.strerror or err})") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=comp[compression],
                              enable_data_crcs=True)  # a damaged scenario or metadata record is found
        self._writer.start(profile="ros2", library=f"formation_ros {__version__}")
        self.ros_distro = ros_distro
        self._schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self.qos: dict[str, str] = {}
        self.type_hashes: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self.first_log_time: int | None = None
        self.last_log_time: int | None = None
        self.closed = False
        self._write_rosbag2_metadata()

    def add_channel(self, topic: str, type_name: str, offered_qos: str = "", type_hash: str = "",
                    schema: bytes | None = None) -> int:
        """Register ``topic`` of ``type_name`` (``pkg/msg/Type``) with its publishers'
        ``offered_qos`` (:func:`qos_yaml`) and type hash (``RIHS01_...``, "" when unknown);
        returns its channel id.  ``schema``: the ``ros2msg`` definition to store (default:
        read from the installed ``.msg`` files)."""
        if topic in self.channels:
            return self.channels[topic]
        pkg, kind, name = _split(type_name)
        full = f"{pkg}/{kind}/{name}"
        if full not in self._schemas:
            self._schemas[full] = self._writer.register_schema(
                name=full, encoding="ros2msg", data=schema if schema else message_definition(full).encode())
        cid = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[full],
            metadata={"offered_qos_profiles": offered_qos, "topic_type_hash": type_hash})
        self.channels[topic] = cid
        self.types[topic] = full
        self.qos[topic] = offered_qos
        self.type_hashes[topic] = type_hash
        self.counts[topic] = 0
        return cid

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """Add one serialized message: ``log_time`` = when it was received, ``publish_time``
        = when it was sent (ns since the epoch of the clock used; default: the log time)."""
        cid = self.channels[topic]
        self.counts[topic] += 1
        if self.first_log_time is None or log_time < self.first_log_time:
            self.first_log_time = log_time
        if self.last_log_time is None or log_time > self.last_log_time:
            self.last_log_time = log_time
        self._writer.add_message(channel_id=cid, log_time=log_time, data=bytes(data),
                                 publish_time=log_time if publish_time is None else publish_time,
                                 sequence=self.counts[topic])

    def attach(self, name: str, data: bytes, media_type: str, time_ns: int) -> None:
        self._writer.add_attachment(create_time=time_ns, log_time=time_ns, name=name,
                                    media_type=media_type, data=data)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def _write_rosbag2_metadata(self) -> None:
        import yaml

        topics = []
        for topic, type_name in self.types.items():
            try:
                profiles = yaml.safe_load(self.qos[topic]) if self.qos[topic] else []
            except yaml.YAMLError:
                profiles = []
            topics.append({"name": topic, "type": type_name,
                           "offered_qos_profiles": profiles if isinstance(profiles, list) else [],
                           "type_description_hash": self.type_hashes[topic],
                           "message_count": self.counts[topic]})
        start = _TIME_MAX if self.first_log_time is None else self.first_log_time
        duration = 0 if self.first_log_time is None else self.last_log_time - self.first_log_time
        self.metadata(ROSBAG2_METADATA, {"serialized_metadata": rosbag2_metadata(
            self.path, topics, start, duration, self.ros_distro)})

    def flush(self) -> None:
        if not self.closed:
            self._writer.flush()

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        """Finish the file: the complete ``rosbag2`` metadata, last chunk, summary, indexes,
        footer."""
        if self.closed:
            return
        self.closed = True
        self._write_rosbag2_metadata()
        self._writer.finish()
        self._file.close()


@dataclass
class BagMessage:
    topic: str
    type_name: str
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class BagContents:
    """What a bag holds besides its messages."""

    channels: dict[str, str] = field(default_factory=dict)  # topic -> type
    schemas: dict[str, bytes] = field(default_factory=dict)  # type -> ros2msg definition
    qos: dict[str, str] = field(default_factory=dict)  # topic -> offered_qos_profiles
    type_hashes: dict[str, str] = field(default_factory=dict)  # topic -> topic_type_hash
    attachments: dict[str, bytes] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: list[BagMessage] = field(default_factory=list)
    complete: bool = True  # False when the file ended early (killed writer) or is damaged
    profile: str = ""
    damage: str = ""  # when not complete: what was found where the reading stopped
    damaged: bool = False  # that was damage, not the end of a cut file

    @property
    def scenario_text(self) -> str | None:
        data = self.attachments.get(SCENARIO_ATTACHMENT)
        if data is None:
            return None
        try:
            return data.decode()
        except UnicodeDecodeError:
            raise BagError(f"attachment {SCENARIO_ATTACHMENT!r} is not text") from None


#: The largest chunk a file may declare (bytes, uncompressed): a damaged size field is
#: refused before anything is allocated for it.
CHUNK_LIMIT = 1 << 30


def read_bag(path: str | Path) -> BagContents:
    """Read every record of an MCAP file in order, tolerating a truncated or damaged end:
    the records before it are returned, ``complete`` is False and ``damage`` says what
    was found there.  Chunk CRCs are checked (a flipped bit in a chunk ends the reading
    at that chunk, it never becomes a wrong value), and no record or chunk may declare
    more than the file holds or :data:`CHUNK_LIMIT`."""
    from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    p = Path(path)
    try:
        f = open(p, "rb")
        size = os.fstat(f.fileno()).st_size
    except OSError as err:
        raise BagError(f"{p}: cannot read ({err.strerror or err})") from None
    out = BagContents()
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}

    def take(rec) -> None:
        if isinstance(rec, Header):
            out.profile = rec.profile
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
            schema = schemas.get(rec.schema_id)
            out.channels[rec.topic] = schema.name if schema else ""
            if schema is not None:
                out.schemas[schema.name] = schema.data
            out.qos[rec.topic] = rec.metadata.get("offered_qos_profiles", "")
            out.type_hashes[rec.topic] = rec.metadata.get("topic_type_hash", "")
        elif isinstance(rec, Message):
            ch = channels.get(rec.channel_id)
            if ch is not None:
                out.messages.append(BagMessage(ch.topic, out.channels[ch.topic], rec.log_time,
                                               rec.publish_time, rec.data))
        elif isinstance(rec, Attachment):
            out.attachments[rec.name] = rec.data
        elif isinstance(rec, Metadata):
            out.metadata[rec.name] = dict(rec.metadata)

    with f:
        reader = StreamReader(f, emit_chunks=True, validate_crcs=True, record_size_limit=size)
        try:
            for rec in reader.records:
                if not isinstance(rec, Chunk):
                    take(rec)
                elif rec.uncompressed_size > CHUNK_LIMIT:
                    raise ValueError(f"a chunk declares {rec.uncompressed_size} bytes")
                else:
                    for inner in breakup_chunk(rec, validate_crc=True):
                        take(inner)
        except Exception as err:  # noqa: BLE001 - any failure of the parser on these bytes is damage
            if not out.profile and not out.channels:
                raise BagError(f"{p}: not an MCAP file ({type(err).__name__}: {str(err)[:200]})") from None
            out.complete = False
            out.damaged, out.damage = _damage(err)
    return out


def _damage(err: Exception) -> tuple[bool, str]:
    """``(damaged, what)``: whether a reading that stopped early found damage rather than
    the end of a cut file, and what, in a few words."""
    from mcap.exceptions import EndOfFile
    from mcap.records import DataEnd

    if isinstance(err, (EndOfFile, EOFError, struct.error)):
        return False, "the file ends inside a record (recorder killed?)"
    if isinstance(getattr(err, "record", None), DataEnd):
        return True, "the data section's CRC does not match: a record outside the chunks (scenario, metadata) is damaged"
    text = " ".join(str(err).split())[:120]
    return True, f"damaged there ({type(err).__name__}{': ' + text if text else ''}); read up to there"


def recover(src: str | Path, dst: str | Path) -> tuple[int, bool]:
    """Copy every readable record of ``src`` (e.g. a file whose recorder was killed) into
    a finished, indexed ``dst``; from an unfinished or damaged ``src``, ``dst`` holds a
    metadata record ``formation_ros_recovered`` saying so (``source``, ``damage``,
    ``damaged``), which ``report`` names.  Never writes over ``src``.  Returns
    ``(messages, src_was_complete)``."""
    import os
    import tempfile

    if Path(dst).resolve() == Path(src).resolve():
        raise BagError(f"{dst}: is the file to recover (write the finished file elsewhere)")
    bag = read_bag(src)
    if bag.profile != "ros2":
        raise BagError(f"{src}: not a ROS 2 recording (MCAP profile {bag.profile!r}, expected 'ros2')")
    dst = Path(dst)
    try:  # written beside dst and renamed at the end: a refusal leaves no partial file
        fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".part", dir=dst.parent if str(dst.parent) else ".")
    except OSError as err:
        raise BagError(f"{dst}: cannot write ({err.strerror or err})") from None
    os.close(fd)
    try:
        w = BagWriter(tmp)
        try:
            for topic, type_name in bag.channels.items():
                w.add_channel(topic, type_name, bag.qos.get(topic, ""), bag.type_hashes.get(topic, ""),
                              schema=bag.schemas.get(type_name))
            for name, data in bag.attachments.items():
                w.attach(name, data, "application/yaml" if name.endswith(".yaml") else "application/octet-stream", 0)
            for name, data in bag.metadata.items():
                if name != ROSBAG2_METADATA:  # the writer writes its own, complete one
                    w.metadata(name, data)
            if not bag.complete:  # the finished file still says what it was made from
                w.metadata(RECOVERED, {"source": str(src), "damage": bag.damage, "damaged": str(bag.damaged).lower()})
            for m in bag.messages:
                w.write(m.topic, m.data, m.log_time, m.publish_time)
        except BagError as err:
            raise BagError(f"{src}: cannot be recovered: {err}") from None
        finally:
            w.close()
        umask = os.umask(0)
        os.umask(umask)
        try:
            os.chmod(tmp, 0o666 & ~umask)  # as a file opened for writing would be
            os.replace(tmp, dst)
        except OSError as err:
            raise BagError(f"{dst}: cannot write ({err.strerror or err})") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return len(bag.messages), bag.complete

