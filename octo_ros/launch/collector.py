"""The run collector: a node in the launcher's process that listens to the run like any observer (the
ground-truth tip pose, the distal chain, the controller's target and /diagnostics) and rebuilds the run record
of :func:`octo_ros.sim.run` step by step with :class:`~octo_ros.ros.run_record.RunRebuilder`, the code a bag
replay runs, so that :func:`octo_ros.sim.summarize` gives the same summary.

It also tells when the graph is up (every expected endpoint discovered and its own readers matched), watches
for a stall, and ends the run as a Future.
"""
from __future__ import annotations

import re

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.msg import Path as PathMsg
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future

from octo_ros.launch.options import GraphOptions
from octo_ros.ros import diagnostics as diag
from octo_ros.ros.names import (
    CONTROLLER_PATH,
    CONTROLLER_TARGET,
    DIAGNOSTICS,
    SIMULATOR_TIP,
    VISION_TIP,
    segment_name,
    segment_topic,
    step_seconds,
)
from octo_ros.ros.qos import record_qos, state_qos
from octo_ros.ros.run_record import RunRebuilder

__all__ = ["Collector", "make_collector"]


class Collector(Node):
    """The collector node: observes a run and rebuilds its record.

    Its raw subscriptions hand the serialized messages to a :class:`~octo_ros.ros.run_record.RunRebuilder`
    (the code a bag replay runs too); the node adds what only a live observer has: the readiness of the
    graph, the progress line, the stall watch and the end of the run as a Future.

    :param settings: RunSettings (arm, trajectory, controller_config, dt, time_limit, info).
    :param options: :class:`~octo_ros.launch.options.GraphOptions` (namespace, realtime, progress, stall_timeout).
    :param context: rclpy Context.

    ``.future`` completes with the :class:`~octo_ros.sim.RunResult`.
    """

    def __init__(self, settings, options: GraphOptions, context):
        super().__init__("collector", namespace=options.namespace, context=context)
        self.stall_timeout = float(options.stall_timeout)
        self.N = settings.arm.N
        self.dt = float(settings.dt)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.record = RunRebuilder(settings, namespace=self.get_namespace(), realtime=options.realtime,
                                   progress=options.progress)
        qos = record_qos(100000)      # transient-local: what was published before a writer matched us
        feeds = self.record.topics
        self._subs = [
            self.create_subscription(kind, topic, lambda data, t=topic: self._feed(t, data), q, raw=True)
            for kind, topic, q in [
                (PoseStamped, self._abs(SIMULATOR_TIP), qos),
                (PoseArray, self._abs(segment_topic(self.N, "chain")), qos),
                (PoseStamped, self._abs(CONTROLLER_TARGET), qos),
                (DiagnosticArray, DIAGNOSTICS, qos),
                (PathMsg, self._abs(CONTROLLER_PATH), state_qos(10)),
            ]]
        assert all(sub.topic_name in feeds for sub in self._subs), "collector topics and the record disagree"
        self._pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, record_qos(100))
        # with faults injected: the reports of the run that are not OK, and the launcher's (fault_summary)
        self.statuses = []               # (wall s, sim s, name, level, message, values)
        self._levels = {}                # status name -> its last level
        if options.faults:
            self.create_subscription(DiagnosticArray, DIAGNOSTICS, self._on_status, qos, raw=True)
        self.future = Future()
        self.last_record_wall = None
        self.result = None
        self._watch = self.create_timer(0.5, self._check_stall, clock=self.steady)

    def _abs(self, name):
        base = self.get_namespace().rstrip("/")
        return name if name.startswith("/") else f"{base}/{name}"

    # ---------------------------------------------------------- graph readiness
    def expected_endpoints(self):
        """(topic, kind, minimum count) of every endpoint the run needs."""
        return [(topic, kind, len(owners)) for topic, kind, owners in self.expected_links()]

    def expected_links(self):
        """(topic, kind ``pub`` | ``sub``, the names of the nodes that own one each) of every endpoint the run
        needs; this collector's own readers are among the owners (``collector``)."""
        N = self.N
        t = self._abs
        seg = segment_name
        need = []
        for i in range(1, N + 1):
            need += [(t(segment_topic(i, "joint_states")), "sub", (seg(i),)),
                     (t(segment_topic(i, "local_pose")), "sub", tuple(seg(j) for j in (i - 1, i + 1) if 1 <= j <= N)),
                     (t(segment_topic(i, "chain")), "sub", (seg(i + 1),) if i < N else ("controller", "collector")),
                     (t(segment_topic(i, "chain")), "pub", (seg(i),)),
                     (t(segment_topic(i, "leg_velocity_cmd")), "pub", ("controller",)),
                     (t(segment_topic(i, "leg_velocity_cmd")), "sub", ("simulator",))]
        need += [(t(SIMULATOR_TIP), "sub", ("tip_vision", "collector")), (t(SIMULATOR_TIP), "pub", ("simulator",)),
                 (t(VISION_TIP), "sub", ("controller",)), (t(VISION_TIP), "pub", ("tip_vision",)),
                 (t(CONTROLLER_TARGET), "pub", ("controller",)),
                 (DIAGNOSTICS, "pub", self._reporters())]
        return need

    def _reporters(self):
        """The nodes that publish on /diagnostics: the N segments, the simulator, tip_vision, the controller."""
        return tuple(segment_name(i) for i in range(1, self.N + 1)) + ("simulator", "tip_vision", "controller")

    def _matched_links(self):
        """(this collector's reader, the nodes whose writers it must be matched to): discovered is not yet
        matched, a reliable message published before its writer has matched this reader is never delivered to
        it, and a lock-step record missing its first state waits for ever (seen across processes).
        /diagnostics: the N segments, the simulator, tip_vision and the controller all publish there, and the
        controller's and the simulator's report of every state are part of the record."""
        owners = (("simulator",), (segment_name(self.N),), ("controller",), self._reporters())
        return list(zip(self._subs, owners))

    def _short_links(self):
        """(topic, kind, owners, discovered count) of the expected endpoints with fewer discovered than owners."""
        short = []
        for topic, kind, owners in self.expected_links():
            have = self.count_subscribers(topic) if kind == "sub" else self.count_publishers(topic)
            if have < len(owners):
                short.append((topic, kind, owners, have))
        return short

    def _seen(self, topic, kind):
        infos = (self.get_subscriptions_info_by_topic(topic) if kind == "sub"
                 else self.get_publishers_info_by_topic(topic))
        return sorted(i.node_name for i in infos)

    def missing_endpoints(self, detail=False):
        """The expected endpoints not discovered yet, and this collector's readers not yet matched (list of
        one-line texts); with ``detail``, each undiscovered one names the nodes whose endpoints of that kind
        were discovered."""
        miss = []
        for topic, kind, owners, have in self._short_links():
            text = f"{topic}: {have}/{len(owners)} {'subscribers' if kind == 'sub' else 'publishers'}"
            if detail:
                text += f" (seen: {', '.join(self._seen(topic, kind)) or 'none'})"
            miss.append(text)
        for sub, owners in self._matched_links():
            have = sub.get_publisher_count()
            if have < len(owners):
                miss.append(f"{sub.topic_name}: {have}/{len(owners)} publishers matched to the collector")
        return miss

    def missing_nodes(self):
        """The nodes (names) whose expected endpoints are not discovered, or the one writer this collector's
        reader is not matched to: the nodes to blame when the graph does not come up. A topic short of its
        count names the owners not among the nodes seen on it; a reader of several writers short of its matches
        names none (it cannot tell which)."""
        nodes = set()
        for topic, kind, owners, _ in self._short_links():
            seen = set(self._seen(topic, kind))
            nodes.update(o for o in owners if o not in seen)
        for sub, owners in self._matched_links():
            if len(owners) == 1 and sub.get_publisher_count() < 1:
                nodes.add(owners[0])
        nodes.discard("collector")
        return nodes

    # ---------------------------------------------------------- inputs
    def _feed(self, topic, data):
        rec = self.record
        if rec.finished:
            return
        steps = len(rec.log.t)
        now = self.steady.now().nanoseconds
        try:
            rec.feed(topic, data, now)
        except Exception as exc:  # noqa: BLE001 - a message the record cannot read is not a run result
            self.get_logger().warning(f"{topic}: message not recorded: {type(exc).__name__}: {exc}",
                                      throttle_duration_sec=1.0)
            return
        if len(rec.log.t) > steps:
            self.last_record_wall = now
        if rec.finished:
            self._done()

    def _done(self):
        if self.future.done():
            return
        rec = self.record
        wall = (self.steady.now().nanoseconds - rec.wall0) * 1e-9 if rec.wall0 is not None else 0.0
        self.result = rec.result(wall=wall)
        self.future.set_result(self.result)

    def _on_status(self, data):
        """Keep the reports that are not OK, the launcher's, and each node's return to OK."""
        ns, statuses = diag.decode(data)
        wall = self.steady.now().nanoseconds * 1e-9
        for st in statuses:
            level = diag.level_name(st.level)
            if level != "OK" or st.name == "launcher" or self._levels.get(st.name, "OK") != "OK":
                self.statuses.append((wall, ns * 1e-9, st.name, level, st.message, dict(st.values)))
            self._levels[st.name] = level

    @property
    def sim_time(self):
        """Simulated time of the simulator's newest state (its tip pose), s (-1 before the first): the faults'
        clock. Not the newest recorded one: while segment N is silent no state is complete (its chain is part
        of the record), and a fault that ends at a simulated time must still come to its end."""
        rec = self.record
        newest = rec.newest_tip_ns * 1e-9 if rec.newest_tip_ns >= 0 else -1.0
        return max(rec.log.t[-1] if rec.log.t else -1.0, newest)

    def report_launcher(self, level, message, values):
        """The launcher's word on a node process (its supervision): logged and on /diagnostics as ``launcher``.

        :param level: "OK" | "WARN" | "ERROR".  :param message: one line.  :param values: key/values.
        """
        log = self.get_logger()
        if level == "ERROR":
            log.error(message)
        elif level == "WARN":
            log.warning(message)
        else:
            log.info(message)
        const = {"OK": diag.OK, "WARN": diag.WARN, "ERROR": diag.ERROR}[level]
        st = diag.status("launcher", "launcher", const, message, values)
        self._pub_diag.publish(diag.array(max(self.record.last_ns, 0), st))

    # ---------------------------------------------------------- the end
    @property
    def finished(self):
        return self.record.finished

    def armed(self):
        """The simulator was started: from now on a silence of stall_timeout is a stall."""
        if self.last_record_wall is None:
            self.last_record_wall = self.steady.now().nanoseconds

    def never_heard_at_start(self):
        """The segments that a neighbour reports never heard (its report on /diagnostics) while no state has been
        recorded since the simulator was started: the nodes to blame for a graph that does not take its first
        step (names; empty once a state is recorded)."""
        if self.finished or self.last_record_wall is None or self.record.last_ns >= 0:
            return set()
        return {name for lvl, msg in self.record.neighbour_reports.values() if lvl != "OK"
                for name in _NEVER_HEARD.findall(msg)}

    def rearm(self):
        """Count the stall timeout from now (a node process was started again)."""
        self.last_record_wall = self.steady.now().nanoseconds

    def fail(self, reason):
        """End the run now (a child died, Ctrl-C, a stall) with ``reason``."""
        self.record.finish(reason, 0)
        self._done()

    def _check_stall(self):
        if self.finished or self.last_record_wall is None:
            return
        quiet = (self.steady.now().nanoseconds - self.last_record_wall) * 1e-9
        if quiet > LIMIT_GRACE and self.record.end_at_limit():
            self._done()                # real time at the time limit: no state can be recorded any more
            return
        if quiet > self.stall_timeout:
            rec = self.record
            silent = [f"{k}: {m}" for k, (lvl, m) in sorted(rec.neighbour_reports.items()) if lvl != "OK"]
            extra = f"; {'; '.join(silent[:4])}" if silent else ""
            at = "since the start" if rec.last_ns < 0 else f"after t = {step_seconds(rec.last_ns, self.dt):g} s"
            self.fail(f"graph stalled: no state recorded for {quiet:.0f} s {at}{extra}")


#: wall seconds without a state recorded after which a real-time record whose simulator reached the time limit ends
#: there (:meth:`~octo_ros.ros.run_record.RunRebuilder.at_limit`): the answers still on their way to the last states
#: take a few ticks (at most ~0.15 s seen on a loaded machine); before, such a run waited for the 30 s stall watch
LIMIT_GRACE = 1.0

#: a segment's neighbour report naming a neighbour it never heard (``nodes.segment``: "segment_02 never heard")
_NEVER_HEARD = re.compile(r"\b(segment_\d{2,}) never heard\b")


def make_collector(settings, options: GraphOptions, context) -> Collector:
    """A :class:`Collector` for a run of ``settings`` under ``options`` in ``context``."""
    return Collector(settings, options, context)
