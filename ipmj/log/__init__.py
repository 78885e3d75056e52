"""Run logs in MCAP: write a ``Run`` to one file, read it back bit for bit.

Layout of a log (all timestamps are SIMULATED time: ``log_time = publish_time = t`` in ns):

====================== ======================= ======== ===========================================
topic                  schema                  encoding one message ...
====================== ======================= ======== ===========================================
``/state``             ``ipmj.State``          protobuf per tick: ``t`` (s), ``theta`` (rad),
                                                        ``theta_dot`` (rad/s), ``x`` (m), ``x_dot`` (m/s)
``/control``           ``ipmj.Control``        protobuf per tick: ``reference`` (m or m/s),
                                                        ``force_commanded``, ``force_applied``,
                                                        ``disturbance`` (N)
``/controller/         ``ipmj.Controller       protobuf per tick, one double per internal signal
internals``            Internals``                      (only registered if the controller has any)
``/status``            ``ipmj.Status``         json     at the start (``running``) and at the end:
                                                        status, reason, time, samples, final_state
====================== ======================= ======== ===========================================

The per-tick channels are protobuf messages (schema encoding ``protobuf``: a serialised
``FileDescriptorSet``; message encoding ``protobuf``) made only of ``double`` fields numbered
1, 2, ...: Foxglove decodes and plots them (``/state.theta``...), NaN and infinities travel as
themselves, and since every field is written, each message has a fixed layout, so a whole
chunk of ticks is written and read as one numpy record array (JSON text of a tick's 9 floats
would spend most of the per-tick logging budget on float formatting alone:
``benchmarks/bench_logging.py`` measures it).
``tests/test_log.py`` decodes the messages with Google's protobuf runtime. ``/status`` is JSON
with a JSON schema; its non-finite numbers are ``null`` (NaN) or the strings
``"Infinity"``/``"-Infinity"``.

Metadata records: ``ipmj.loop.record`` (the run's metadata; strings as they are, other values as JSON
text), ``ipmj.log`` (format version, signal names, sample count), ``versions`` (ipmj, mujoco,
numpy, mcap, Python, platform). Attachment ``model.xml`` (``application/xml``): the MJCF that
was simulated. Messages are in zstd-compressed chunks with CRCs, a data-section CRC, and the
usual summary (chunk, message, metadata and attachment indexes, statistics).

Written whole: a log goes to a temporary ``.NAME.HOST-PID-TAG.partial`` in the same folder and is
renamed onto its name once finished (``ipmj.files``); a writer that fails removes it.

A truncated log (such as a killed writer's temporary) gives back every complete chunk; it is
then reported, never returned silently: ``read`` raises ``IncompleteLogError`` (carrying the
partial run) unless ``allow_incomplete=True``, and the partial run's status is
``"incomplete"``. A damaged file (CRC mismatch, undecodable chunk) raises ``LogCorruptError``.

A log is untrusted input: every length and size in it is checked against the bytes that hold
it before anything is allocated (``scanner``), and its ``model.xml``, which ``replay`` and
``video`` compile, is refused (``UnsafeModelError``) if it reaches outside itself: includes,
files, asset folders, plugins, paths, DOCTYPEs (``model_guard.check_model_xml``). Reading
raises nothing but ``LogError`` subclasses on any damaged file (``tests/test_log_fuzz.py``).

Modules: ``schemas`` (topics, fields, descriptors, payload layout), ``mcap_writer`` (the MCAP
framing and the vectorised chunk writer), ``writer`` (``write``, ``RunLogger``), ``scanner``
(one checked pass over a file's records), ``reader`` (``read``), ``describe`` (``info``),
``model_guard`` (``check_model_xml``).

It may import ``ipmj.files``, the plant and the loop (the ``Run`` record); never ``ipmj.output``.
"""

from __future__ import annotations

from ipmj.log.describe import ChannelInfo, LogInfo, info
from ipmj.log.errors import IncompleteLogError, LogCorruptError, LogError, LogFormatError, UnsafeModelError
from ipmj.log.mcap_writer import MAGIC
from ipmj.log.model_guard import check_model_xml
from ipmj.log.reader import read
from ipmj.log.schemas import (
    CONTROL_NAMES,
    FORMAT,
    FORMAT_VERSION,
    TOPIC_CONTROL,
    TOPIC_INTERNALS,
    TOPIC_STATE,
    TOPIC_STATUS,
    TOPIC_MEASURED_STATE,
)
from ipmj.log.writer import (
    DEFAULT_CHUNK_TICKS,
    DEFAULT_COMPRESSION_LEVEL,
    RunLogger,
    check_writable,
    versions,
    write,
)

__all__ = [
    "write",
    "read",
    "info",
    "check_writable",
    "versions",
    "RunLogger",
    "LogInfo",
    "ChannelInfo",
    "LogError",
    "LogFormatError",
    "LogCorruptError",
    "IncompleteLogError",
    "UnsafeModelError",
    "check_model_xml",
    "TOPIC_STATE",
    "TOPIC_CONTROL",
    "TOPIC_INTERNALS",
    "TOPIC_STATUS",
    "TOPIC_MEASURED_STATE",
    "CONTROL_NAMES",
    "DEFAULT_CHUNK_TICKS",
    "DEFAULT_COMPRESSION_LEVEL",
    "FORMAT",
    "FORMAT_VERSION",
    "MAGIC",
]
