"""Who commands the arm: one commander at a time, every other sender refused (ROS-free).

ros2_control's resource manager lets exactly one controller claim a command interface; this is the same rule
for the simulator's leg commands. The simulator accepts ``segment_NN/leg_velocity_cmd`` from one node, the
*commander* (its parameter ``commander``, default the namespace's ``controller``), and refuses, counts and
reports every command from any other sender. Hand-over is explicit (:meth:`CommandOwnership.hand_over`).

A refusal is a condition per sender, said twice (:class:`RefusalEvent`): when the first command of that sender
is refused, and when it has sent none for ``quiet_after`` s (with how many were refused over how long), never
once per message.

Senders are fully qualified node names (``/octo/controller_b``). How a node learns the sender of a message is
its business (:mod:`octo_ros.nodes.simulator`: the name the commander writes into the command's header, as
rclpy 7.1 gives a subscription no publisher gid); the policy only compares names.
"""
from __future__ import annotations

import re
from typing import NamedTuple, Optional

__all__ = ["CommandOwnership", "RefusalEvent", "resolve_node_name"]

_NAME = re.compile(r"^/?([A-Za-z_][A-Za-z0-9_]*/)*[A-Za-z_][A-Za-z0-9_]*$")


def resolve_node_name(name: str, namespace: str) -> str:
    """The fully qualified name of node ``name`` seen from ``namespace``: ``controller`` in ``/octo`` ->
    ``/octo/controller``; an absolute name (``/arm2/controller``) is kept.

    :raises ValueError: ``name`` is not a ROS node name (letters, digits, underscores, '/' between namespaces).
    """
    name = str(name).strip()
    if not _NAME.match(name):
        raise ValueError(f"{name!r} is not a node name (letters, digits and underscores, not starting with a "
                         "digit; an absolute name starts with '/')")
    if name.startswith("/"):
        return name
    base = "/" + str(namespace).strip("/")
    return f"{base.rstrip('/')}/{name}"


class RefusalEvent(NamedTuple):
    """A sender's commands began (``started``) or ceased (``ended``) to be refused."""

    kind: str
    sender: str        #: who sent them (fully qualified node name, or a description of an unnamed sender)
    topic: str         #: the topic of the first (started) or last (ended) refused command
    count: int         #: commands refused in this episode (started: 1)
    total: int         #: commands of this sender refused since the start
    since: float       #: when the episode started (the caller's clock, s)
    duration: float    #: how long it lasted (ended), s

    def text(self, commander: str) -> str:
        """One line for the log and /diagnostics."""
        if self.kind == "started":
            return (f"refusing leg commands from {self.sender}: the commander is {commander} (first on "
                    f"{self.topic})")
        return (f"no more leg commands from {self.sender}: {self.count} refused over {self.duration:.3g} s "
                f"({self.total} in all)")


class CommandOwnership:
    """The commander and the refused senders (see the module docstring).

    :param commander: node name of the commander (relative to ``namespace`` or absolute).
    :param namespace: namespace the name is resolved in (the simulator's).
    :param quiet_after: seconds without a refused command of a sender before its refusal counts as ended.
    :raises ValueError: ``commander`` is not a node name.
    """

    def __init__(self, commander: str, namespace: str, quiet_after: float = 1.0):
        self.namespace = namespace
        self.commander = resolve_node_name(commander, namespace)
        self.quiet_after = float(quiet_after)
        self.refused: dict = {}       # sender -> commands refused since the start
        self._active: dict = {}       # sender -> [since, last seen, count, topic]

    @property
    def total(self) -> int:
        """Commands refused since the start, every sender."""
        return sum(self.refused.values())

    @property
    def refusing(self) -> list:
        """The senders whose refusal has not ended yet."""
        return sorted(self._active)

    def is_commander(self, sender: str) -> bool:
        """Whether ``sender`` (a fully qualified node name) is the commander."""
        return sender == self.commander

    def hand_over(self, name: str):
        """Make ``name`` the commander; returns (old, new) fully qualified names.

        The new commander's refusal episode (if it was being refused) ends with the hand-over: its next
        commands are accepted. :raises ValueError: not a node name.
        """
        new = resolve_node_name(name, self.namespace)
        old, self.commander = self.commander, new
        self._active.pop(new, None)
        return old, new

    def refuse(self, sender: str, topic: str, now: float) -> Optional[RefusalEvent]:
        """Count one refused command of ``sender`` on ``topic`` at ``now`` (s); the ``started`` event if it is
        the first of an episode, else None."""
        self.refused[sender] = self.refused.get(sender, 0) + 1
        ep = self._active.get(sender)
        if ep is not None:
            ep[1], ep[2], ep[3] = now, ep[2] + 1, topic
            return None
        self._active[sender] = [now, now, 1, topic]
        return RefusalEvent("started", sender, topic, 1, self.refused[sender], now, 0.0)

    def expire(self, now: float) -> list:
        """The ``ended`` events of the senders that sent nothing for ``quiet_after`` s before ``now``."""
        out = []
        for sender in [s for s, ep in self._active.items() if now - ep[1] >= self.quiet_after]:
            since, last, count, topic = self._active.pop(sender)
            out.append(RefusalEvent("ended", sender, topic, count, self.refused[sender], since, last - since))
        return out

    def others(self, publishers) -> list:
        """The fully qualified names among ``publishers`` (node names of a command topic's writers) that are
        not the commander, sorted, each once."""
        return sorted({p for p in publishers if p != self.commander})
