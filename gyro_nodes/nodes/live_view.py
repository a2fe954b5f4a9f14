"""The running suite in Foxglove: the graph's topics over the Foxglove WebSocket protocol.

The node serves the topics of the ROS graph it runs in to Foxglove (the app, or any client
of the Foxglove WebSocket protocol) with ``foxglove-sdk``, the Python bindings of Foxglove's
own Rust server; no system ROS and no ``foxglove_bridge`` are needed.

- Every ``discover_s`` seconds it reads the graph's topics
  (``get_topic_names_and_types``). Each one whose name matches one of the
  ``allowed_topics`` patterns (:func:`fnmatch.fnmatchcase` globs, matched against the full
  name, ``/`` included: ``*`` matches across namespaces) is advertised as a channel with
  message encoding ``cdr`` and its ``ros2msg`` schema
  (:func:`msgs_util.schema.message_definition`: the definition rosbag2 and the suite's bags
  carry; ``ros2idl`` for an IDL-only type). A topic that is gone from the graph is
  unadvertised (its channel closed). A topic whose type is not installed here is skipped
  (counted as ``skipped_unknown_type``).
- A ROS subscription exists only while at least one client subscribes to the channel
  (the SDK's ``ServerListener.on_subscribe`` / ``on_unsubscribe``, handed to the executor
  through a flag polled at 20 Hz): a topic nobody looks at costs nothing. The subscription is
  ``raw=True`` and the CDR bytes go to the client unchanged: no decode, no re-encode.
  Its QoS follows the topic's publishers (reliable and transient local only where they all
  are, so that latched records such as ``roll/params`` reach a late client), with the
  suite's data depth (1000).
- **Forwarding is drained, not called back.** The subscriptions belong to a second node of
  the process, ``<name>_tap``, that no executor spins; a steady timer at ``drain_hz``
  (100 Hz) takes every message waiting in each of them and hands it to the SDK. Measured
  with 7 topics at 1 kHz: 11 us of CPU a message taken so, against 19 us for the
  EventsExecutor's callback per message (the executor's dispatch is most of what a
  forwarded message costs; the SDK's ``Channel.log`` is about 10 us more either way). The
  price is up to ``1 / drain_hz`` of latency (10 ms), inside the issue's 50 ms.
- A message's timestamp (the ``log_time`` of the SDK, the ``timestamp`` of the protocol's
  message frame) is its log time as a recorder would write it: its reception time (the
  middleware's ``received_timestamp``, the system clock, as rosbag2 records it), or with
  ``use_sim_time`` the node's clock when it is drained, the ``/clock`` time (a
  ``bag_player`` replay then looks live).
- Per client, the SDK keeps a bounded queue of ``client_queue`` outgoing messages
  (``message_backlog_size``): when it is full the oldest data message is dropped, so a
  slow client never stalls the suite. foxglove-sdk 0.30.3 does not count these drops (no
  counter, no callback: ``client_drops`` says so); its only signal is a log record
  ``outbox for client ADDR full`` (Rust ``tracing`` at INFO, forwarded by pyo3_log to the
  Python logger :data:`OUTBOX_LOGGER`), throttled to at most one per 30 s for the whole
  process. The node listens to that logger (:func:`outbox_reports`) and shows the records
  on ``/diagnostics`` as what they are, episodes and not message counts:
  ``client_outbox_full_events`` (records since the node started), the last client's
  address and the record's age, and level WARN for :data:`OUTBOX_WARN_S` after a record.
  The throttle and the logger are per process, not per server: several servers in one
  process each show every record. ``FOXGLOVE_LOG_LEVEL`` set to ``warn`` or above
  silences the records.
- Time: with ``use_sim_time`` (beside a ``bag_player`` replay publishing ``/clock``) the
  server offers the protocol's ``time`` capability and broadcasts the node's clock (the
  last ``/clock``) at most ``time_hz`` times a second, whenever it changed, so that
  Foxglove's time follows the replay.
- Clients may not publish into the graph unless ``allow_client_publish`` is true: without
  it the server does not advertise the ``clientPublish`` capability and the SDK refuses a
  client's ``advertise`` (a status message to that client). With it, a client channel of
  encoding ``cdr`` and a known ``schemaName`` gets a ROS publisher of that type and its
  bytes are published as they come.

Parameters: ``address`` (``127.0.0.1``: loopback only; reach it from a laptop through an
SSH tunnel, see docs/live.md), ``port`` (8765; 0 takes a free port, which the diagnostics
and :attr:`LiveViewNode.port` report; a port in use is refused at start-up),
``allowed_topics``, ``allow_client_publish``, ``discover_s``, ``client_queue``,
``publish_hz``, ``drain_hz``, ``time_hz``.

Publishes ``/diagnostics``: one status named after the node (``live_view``), keys
``address``, ``port``, ``channels``, ``subscribed_channels``,
``ros_subscriptions``, ``received``, ``forwarded``, ``advertised_total``,
``unadvertised_total``, ``skipped_unknown_type``, ``client_published``,
``client_refused``, ``time_broadcasts``, ``client_queue``, ``client_drops``,
``client_outbox_full_events``, ``client_outbox_full_meaning``,
``client_outbox_full_last_client``, ``client_outbox_full_last_age_s``, ``client_publish``,
``sim_time``.
"""

import fnmatch
import logging
import re
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from gyro_nodes.core.errors import ParameterError
from msgs_util.diagnostics import Status, serialize_diagnostic_array
from msgs_util.schema import SchemaNotFoundError, message_class, message_definition

from ._common import QOS_DATA, run
from ._params import ParameterTable, Spec, float_spec

__all__ = ['LiveViewNode', 'SPECS', 'PortInUseError', 'main', 'outbox_reports']

SPECS = [
    Spec('address', '127.0.0.1', 'address the WebSocket server listens on', read_only=True),
    Spec(
        'port',
        8765,
        'TCP port of the WebSocket server (0: any free port)',
        0,
        65535,
        read_only=True,
    ),
    Spec(
        'allowed_topics',
        ['*'],
        'fnmatch patterns of the topics served (full names; * crosses namespaces)',
        read_only=True,
    ),
    Spec('allow_client_publish', False, 'let clients publish into the ROS graph', read_only=True),
    float_spec(
        'discover_s',
        1.0,
        'period of the topic discovery (s, wall clock)',
        0.0,
        3600.0,
        low_open=True,
        read_only=True,
    ),
    Spec(
        'client_queue',
        1024,
        'outgoing messages buffered per client (oldest dropped)',
        1,
        1_000_000,
        read_only=True,
    ),
    float_spec(
        'publish_hz', 1.0, 'rate of /diagnostics (Hz)', 0.0, 1000.0, low_open=True, read_only=True
    ),
    float_spec(
        'drain_hz',
        100.0,
        'rate at which waiting messages are taken and forwarded (Hz, wall clock)',
        1.0,
        10000.0,
        read_only=True,
    ),
    float_spec(
        'time_hz',
        10.0,
        'with use_sim_time: highest rate of the time broadcast to clients (Hz, wall clock)',
        0.0,
        1000.0,
        low_open=True,
        read_only=True,
    ),
]

CLIENT_DROPS = 'not reported by foxglove-sdk'

#: The Python logger of foxglove-sdk's ``outbox for client ADDR full`` record: the Rust
#: target ``foxglove::websocket::connected_client::send_lossy`` as pyo3_log names it
#: (measured with foxglove-sdk 0.30.3).
OUTBOX_LOGGER = 'foxglove.websocket.connected_client.send_lossy'
#: The SDK's throttle of that record: one per this many seconds, for the whole process.
OUTBOX_THROTTLE_S = 30.0
#: The status stays WARN this long after a record (two throttle periods: while a client
#: keeps overflowing, the next record comes at most 30 s after the last, plus the time to
#: the next drop).
OUTBOX_WARN_S = 2 * OUTBOX_THROTTLE_S
OUTBOX_MEANING = (
    'episodes logged by foxglove-sdk (at most one per 30 s per process), not message counts'
)
_OUTBOX_RE = re.compile(r'outbox for client (\S+) full')


class _OutboxHandler(logging.Handler):
    """The SDK's full-outbox records, process-wide; runs on the thread that logged (the
    one calling ``Channel.log``): it only counts and notes the address."""

    def __init__(self):
        super().__init__(logging.INFO)
        self._guard = threading.Lock()
        self._count = 0
        self._last = None

    def emit(self, record):
        m = _OUTBOX_RE.search(record.getMessage())
        if m is None:
            return
        with self._guard:
            self._count += 1
            self._last = (time.monotonic(), m.group(1))

    def snapshot(self):
        with self._guard:
            return self._count, self._last


_OUTBOX = None
_OUTBOX_INSTALL = threading.Lock()


def outbox_reports():
    """``(count, last)`` of the SDK's ``outbox for client ADDR full`` records in this
    process so far; ``last`` is ``(time.monotonic() of the record, ADDR)`` or None.

    The first call puts a handler on :data:`OUTBOX_LOGGER` and lowers that logger's level
    to INFO if it is above (the record is INFO); pyo3_log caches a logger's level at its
    first record, so this is done before a server starts.
    """
    global _OUTBOX
    with _OUTBOX_INSTALL:
        if _OUTBOX is None:
            logger = logging.getLogger(OUTBOX_LOGGER)
            if logger.getEffectiveLevel() > logging.INFO:
                logger.setLevel(logging.INFO)
            _OUTBOX = _OutboxHandler()
            logger.addHandler(_OUTBOX)
    return _OUTBOX.snapshot()


def _never_called(data):
    """The tap's subscription callback: no executor spins the tap, :meth:`drain` takes."""


class PortInUseError(ParameterError):
    """The port the server should listen on is taken."""


class _Listener:
    """The SDK's ServerListener: runs on the server's thread, only records and wakes."""

    def __init__(self, node):
        self._node = node

    def on_subscribe(self, client, channel):
        self._node._demand(channel.id, +1)

    def on_unsubscribe(self, client, channel):
        self._node._demand(channel.id, -1)

    def on_client_advertise(self, client, channel):
        self._node._client_channel(client.id, channel)

    def on_client_unadvertise(self, client, client_channel_id):
        self._node._client_channel_gone(client.id, client_channel_id)

    def on_message_data(self, client, client_channel_id, data):
        self._node._client_message(client.id, client_channel_id, data)


class _Served:
    """One advertised topic: its channel, and its ROS subscription while one is wanted."""

    __slots__ = ('topic', 'type_name', 'channel', 'subscription', 'received', 'forwarded', 'cls')

    def __init__(self, topic, type_name, channel):
        self.topic, self.type_name, self.channel = topic, type_name, channel
        self.cls = message_class(type_name)
        self.subscription = None
        self.received = 0
        self.forwarded = 0


class LiveViewNode(Node):
    """The graph's topics served over the Foxglove WebSocket protocol.

    Raises
    ------
    ParameterError
        At start-up, for a refused parameter; :class:`PortInUseError` when the port is
        taken.
    """

    def __init__(self, node_name='live_view', **kwargs):
        import foxglove

        super().__init__(node_name, **kwargs)
        self._table = ParameterTable(self, SPECS)
        v = self._table.values
        self._table.check(v)
        self._address = str(v['address'])
        self._patterns = [str(p) for p in v['allowed_topics']]
        if not self._patterns or not all(self._patterns):
            raise ParameterError(
                'allowed_topics', v['allowed_topics'], 'must hold at least one non-empty pattern'
            )
        self._allow_publish = bool(v['allow_client_publish'])
        self._queue = int(v['client_queue'])
        self._lock = threading.Lock()
        self._wanted = {}  # channel id -> number of client subscriptions
        self._client_events = []  # (kind, args) from the server's thread
        self._served = {}  # topic -> _Served
        self._by_id = {}  # channel id -> _Served
        self._client_pubs = {}  # (client id, client channel id) -> ROS publisher
        self.counts = {
            'advertised_total': 0,
            'unadvertised_total': 0,
            'skipped_unknown_type': 0,
            'client_published': 0,
            'client_refused': 0,
        }
        self._skipped = set()
        self._clients = set()
        self._outbox_base = outbox_reports()[0]
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._time_ns = None  # the last time broadcast
        self.counts['time_broadcasts'] = 0
        self._fox = foxglove.Context()
        # the subscriptions' node: no executor spins it, the drain timer takes its messages
        self._tap = Node(
            f'{self.get_name()}_tap',
            context=self.context,
            namespace=self.get_namespace(),
            start_parameter_services=False,
            enable_rosout=False,
        )
        self._draining = []  # the _Served with a subscription
        self._drain_limit = QOS_DATA.depth  # at most a history's worth a drain and topic
        # the server's thread only records and sets this flag; a 20 Hz steady timer acts on
        # it (the EventsExecutor has no guard conditions)
        self._dirty = False
        self.create_timer(0.05, self._poll, clock=Clock(clock_type=ClockType.STEADY_TIME))
        capabilities = [foxglove.Capability.ClientPublish] if self._allow_publish else []
        if self._sim_time:
            capabilities.append(foxglove.Capability.Time)
        try:
            self._server = foxglove.start_server(
                name=self.get_fully_qualified_name(),
                host=self._address,
                port=int(v['port']),
                capabilities=capabilities,
                server_listener=_Listener(self),
                supported_encodings=['cdr'],
                context=self._fox,
                message_backlog_size=self._queue,
            )
        except RuntimeError as e:
            if 'in use' in str(e):
                raise PortInUseError(
                    'port', v['port'], f'is in use on {self._address} ({e})'
                ) from None
            raise ParameterError(
                'address', f'{self._address}:{v["port"]}', f'cannot be bound ({e})'
            ) from None
        self.port = self._server.port
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.discover()
        self.create_timer(float(v['discover_s']), self.discover)
        self.create_timer(
            1.0 / float(v['drain_hz']), self.drain, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.create_timer(1.0 / float(v['publish_hz']), self.publish_diagnostics)
        if self._sim_time:
            self.create_timer(
                1.0 / float(v['time_hz']),
                self.broadcast_time,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )
        self.get_logger().info(
            f'Foxglove WebSocket server on ws://{self._address}:{self.port} '
            f'(topics {", ".join(self._patterns)})'
        )

    # -- the graph ---------------------------------------------------------------------
    def _allowed(self, topic):
        return any(fnmatch.fnmatchcase(topic, p) for p in self._patterns)

    def discover(self):
        """Advertise the allowed topics now in the graph, unadvertise the vanished ones."""
        import foxglove

        present = {}
        for topic, types in self.get_topic_names_and_types():
            if types and self._allowed(topic) and self.count_publishers(topic) > 0:
                present[topic] = types[0]
        for topic in [t for t in self._served if t not in present]:
            self._unadvertise(topic)
        for topic, type_name in present.items():
            served = self._served.get(topic)
            if served is not None and served.type_name == type_name:
                continue
            if served is not None:  # the type changed: a new channel
                self._unadvertise(topic)
            try:
                definition = message_definition(type_name)
                message_class(type_name)
            except (SchemaNotFoundError, ValueError):
                if (topic, type_name) not in self._skipped:
                    self._skipped.add((topic, type_name))
                    self.counts['skipped_unknown_type'] += 1
                continue
            schema = foxglove.Schema(
                name=definition.name, encoding=definition.encoding, data=definition.text.encode()
            )
            channel = foxglove.Channel(
                topic, schema=schema, message_encoding='cdr', context=self._fox
            )
            served = _Served(topic, type_name, channel)
            self._served[topic] = served
            self._by_id[channel.id()] = served
            self.counts['advertised_total'] += 1
        self._reconcile()

    def _unadvertise(self, topic):
        served = self._served.pop(topic)
        self._by_id.pop(served.channel.id(), None)
        if served.subscription is not None:
            self._tap.destroy_subscription(served.subscription)
            served.subscription = None
            self._draining = [d for d in self._draining if d is not served]
        served.channel.close()
        with self._lock:
            self._wanted.pop(served.channel.id(), None)
        self.counts['unadvertised_total'] += 1

    # -- subscriptions, on the executor ----------------------------------------------
    def _demand(self, channel_id, step):
        with self._lock:
            self._wanted[channel_id] = max(0, self._wanted.get(channel_id, 0) + step)
        self._dirty = True

    def _qos(self, topic):
        infos = self.get_publishers_info_by_topic(topic)
        reliable = bool(infos) and all(
            i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos
        )
        latched = bool(infos) and all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
        )
        return QoSProfile(
            # the suite's own depth for data (QOS_DATA): a roll generator catching up
            # publishes many samples in one callback, and the executor hands them on after it
            depth=QOS_DATA.depth,
            history=HistoryPolicy.KEEP_LAST,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )

    def _poll(self):
        if self._dirty:
            self._reconcile()

    def _reconcile(self):
        with self._lock:
            self._dirty = False
            wanted = {cid for cid, n in self._wanted.items() if n > 0}
            events, self._client_events = self._client_events, []
        for served in list(self._served.values()):
            want = served.channel.id() in wanted
            if want and served.subscription is None:
                served.subscription = self._tap.create_subscription(
                    served.cls, served.topic, _never_called, self._qos(served.topic), raw=True
                )
            elif not want and served.subscription is not None:
                self._tap.destroy_subscription(served.subscription)
                served.subscription = None
        self._draining = [d for d in self._served.values() if d.subscription is not None]
        for kind, args in events:
            self._client_event(kind, *args)

    def drain(self):
        """Forward every message waiting in the subscriptions (module notes); returns how
        many."""
        sim_now = self.get_clock().now().nanoseconds if self._sim_time else None
        limit = self._drain_limit
        total = 0
        for served in self._draining:
            sub = served.subscription
            if sub is None:
                continue
            log, cls, n = served.channel.log, served.cls, 0
            try:
                handle = sub.handle
                with handle:
                    take = handle.take_message
                    while n < limit:
                        m = take(cls, True)
                        if m is None:
                            break
                        n += 1
                        served.received += 1
                        t = sim_now if sim_now is not None else m[1]['received_timestamp']
                        log(m[0], log_time=t or time.time_ns())
                        served.forwarded += 1
            except InvalidHandle:  # destroyed meanwhile (the topic vanished)
                pass
            total += n
        return total

    # -- client publishing -----------------------------------------------------------
    def _client_channel(self, client_id, channel):
        with self._lock:
            self._client_events.append(('advertise', (client_id, channel)))
        self._dirty = True

    def _client_channel_gone(self, client_id, channel_id):
        with self._lock:
            self._client_events.append(('unadvertise', (client_id, channel_id)))
        self._dirty = True

    def _client_message(self, client_id, channel_id, data):
        with self._lock:
            self._client_events.append(('data', (client_id, channel_id, bytes(data))))
        self._dirty = True

    def _client_event(self, kind, client_id, *args):
        key = (client_id, args[0] if kind != 'advertise' else args[0].id)
        if kind == 'advertise':
            channel = args[0]
            if not self._allow_publish or channel.encoding != 'cdr':
                self.counts['client_refused'] += 1
                return
            try:
                cls = message_class(channel.schema_name)
            except (SchemaNotFoundError, ValueError):
                self.counts['client_refused'] += 1
                return
            self._client_pubs[key] = self.create_publisher(cls, channel.topic, 10)
        elif kind == 'unadvertise':
            pub = self._client_pubs.pop(key, None)
            if pub is not None:
                self.destroy_publisher(pub)
        else:
            pub = self._client_pubs.get(key)
            if pub is None:
                self.counts['client_refused'] += 1
                return
            pub.publish(args[1])
            self.counts['client_published'] += 1

    # -- time --------------------------------------------------------------------------
    def broadcast_time(self):
        """With ``use_sim_time``: send the clients the node's time (the last ``/clock``)
        if it changed since the last broadcast; returns it, or None if nothing was sent."""
        now_ns = self.get_clock().now().nanoseconds
        if not self._sim_time or now_ns <= 0 or now_ns == self._time_ns:
            return None
        self._server.broadcast_time(now_ns)
        self._time_ns = now_ns
        self.counts['time_broadcasts'] += 1
        return now_ns

    # -- diagnostics -------------------------------------------------------------------
    def served(self):
        """``{topic: (type, subscribed, received, forwarded)}`` of the advertised topics."""
        return {
            t: (s.type_name, s.subscription is not None, s.received, s.forwarded)
            for t, s in self._served.items()
        }

    def status(self):
        """The ``(name, level, message, hardware_id, values)`` of the node's status."""
        with self._lock:
            subscribed = sum(1 for n in self._wanted.values() if n > 0)
        served = self._served.values()
        values = {
            'address': self._address,
            'port': self.port,
            'channels': len(self._served),
            'subscribed_channels': subscribed,
            'ros_subscriptions': sum(s.subscription is not None for s in served),
            'received': sum(s.received for s in served),
            'forwarded': sum(s.forwarded for s in served),
            **self.counts,
            'client_queue': self._queue,
            'client_drops': CLIENT_DROPS,
        }
        count, last = outbox_reports()
        events = count - self._outbox_base
        age_s = None if last is None or events == 0 else time.monotonic() - last[0]
        values.update(
            {
                'client_outbox_full_events': events,
                'client_outbox_full_meaning': OUTBOX_MEANING,
                'client_outbox_full_last_client': '' if age_s is None else last[1],
                'client_outbox_full_last_age_s': '' if age_s is None else round(age_s, 1),
                'client_publish': self._allow_publish,
                'sim_time': self._sim_time,
            }
        )
        message = (
            f'ws://{self._address}:{self.port}: {values["channels"]} channels, '
            f'{subscribed} subscribed'
        )
        level = 0
        if age_s is not None and age_s < OUTBOX_WARN_S:
            level = 1
            message += (
                f'; outbox of client {last[1]} full {age_s:.0f} s ago: its oldest messages '
                'dropped (foxglove-sdk logs such episodes at most once per 30 s, no counts)'
            )
        name = self.get_fully_qualified_name()
        return name.lstrip('/'), level, message, name, values

    def publish_diagnostics(self):
        """Publish the node's ``/diagnostics`` status now; returns the serialized array."""
        arr = serialize_diagnostic_array(
            self.get_clock().now().nanoseconds, [Status(*self.status())]
        )
        self._diag_pub.publish(arr)
        return arr

    def destroy_node(self):
        """Stop the server (clients are disconnected), close the channels, destroy the node."""
        server, self._server = getattr(self, '_server', None), None
        if server is not None:
            server.stop()
        for served in list(getattr(self, '_served', {}).values()):
            served.channel.close()
        tap, self._tap = getattr(self, '_tap', None), None
        if tap is not None:
            tap.destroy_node()
        return super().destroy_node()


def main(args=None):
    """Executable ``live_view``."""
    return run(LiveViewNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
