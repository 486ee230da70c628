"""A run's own health, summarised from its record: held frames, stalls, skipped messages.

The sim records, frame by frame, which cameras held and why (``/multicam/health``,
:mod:`multicam_sim.health`); a bag reader counts the messages it skipped
(``RunRecord.rejected``). :func:`summarise_health` turns both into the ``health`` part of
``summary.json`` (and of ``multicam episode --json``), which ``multicam bag info``,
``evaluate`` and ``compare`` show. A run is **flagged** when

- a camera held on a frame because of a driver fault, the e-stop or the watchdog (a
  stalled policy), or held on more than :data:`STALL_S` of consecutive frames for any
  reason (``stalled``: e.g. a paused driver, which cannot say so itself), or
- a reader skipped a message that does not conform (a foreign or malformed publisher).

A lone ``late`` frame (realtime jitter: the driver's answer came after the tick) is
counted but does not flag the run, and so are the messages the graph's own nodes
rejected while it ran (a foreign publisher's, which never reached the run's data; their
diagnostics in the bag: ``rejected_by_nodes``). No rclpy import.
"""

from __future__ import annotations

from collections import Counter

from multicam_common.record import RunRecord
from multicam_sim.health import DRIVER_HOLD_STATES, HELD_REASONS, parse_held_name

STALL_S = 1.0  # held this long in a row (the drivers' default watchdog_s) is a stall
HELD = "held"
REJECTED = "rejected"


def held_cameras(values: dict[str, float]) -> dict[int, str]:
    """camera -> reason of one frame's ``/multicam/health`` values."""
    held = {}
    for name, value in values.items():
        parsed = parse_held_name(name)
        if parsed is not None and value:
            held[parsed[0]] = parsed[1]
    return held


def summarise_health(record: RunRecord) -> dict:
    """The ``health`` summary of a run (module docstring).

    Returns:
        ``{"flagged", "flags", "held_frames", "held_frames_by_reason", "stalled_frames",
        "longest_hold_frames", "rejected_messages", "rejected_by_nodes"}``: frames on which
        any camera held (for each reason, and in stalls), the longest run of consecutive
        held frames of one camera, the messages the reader skipped by topic and reason,
        and what each node of the graph rejected (``<topic>_<reason>`` -> count).
    """
    stall_frames = max(1, round(STALL_S / record.dt_s))
    by_reason: Counter = Counter()
    held_frames = set()
    runs: dict[int, list[int]] = {}  # camera -> consecutive held frames ending at the last
    stalled: set[int] = set()
    longest = 0
    for frame, values in enumerate(record.health):
        held = held_cameras(values)
        if held:
            held_frames.add(frame)
        for reason in set(held.values()):
            by_reason[reason] += 1
        for camera in set(runs) | set(held):
            run = runs.setdefault(camera, [])
            if camera not in held:
                run.clear()
                continue
            run.append(frame)
            longest = max(longest, len(run))
            if len(run) > stall_frames:
                stalled.update(run)
    flags = []
    if stalled or any(by_reason[reason] for reason in DRIVER_HOLD_STATES):
        flags.append(HELD)
    if record.rejected:
        flags.append(REJECTED)
    return {
        "flagged": bool(flags),
        "flags": flags,
        "held_frames": len(held_frames),
        "held_frames_by_reason": {reason: by_reason[reason] for reason in HELD_REASONS},
        "stalled_frames": len(stalled),
        "longest_hold_frames": longest,
        "rejected_messages": {topic: dict(kinds) for topic, kinds in record.rejected.items()},
        "rejected_by_nodes": {node: dict(kinds) for node, kinds in record.node_rejected.items()},
    }


def health_text(health: dict) -> str:
    """One line for people: ``ok`` or ``FLAGGED``, and what was held or skipped."""
    parts = []
    if health["held_frames"]:
        reasons = ", ".join(
            f"{reason} {n}" for reason, n in health["held_frames_by_reason"].items() if n
        )
        parts.append(f"a camera held on {health['held_frames']} frames ({reasons})")
    if health["stalled_frames"]:
        parts.append(f"{health['stalled_frames']} of them in holds longer than {STALL_S:g} s")
    rejected = health["rejected_messages"]
    if rejected:
        kinds = "; ".join(
            f"{topic} " + ", ".join(f"{reason} {n}" for reason, n in counts.items())
            for topic, counts in rejected.items()
        )
        total = sum(sum(counts.values()) for counts in rejected.values())
        parts.append(f"skipped {total} messages that do not conform ({kinds})")
    by_nodes = health.get("rejected_by_nodes", {})
    if by_nodes:
        total = sum(sum(counts.values()) for counts in by_nodes.values())
        parts.append(f"the graph's nodes rejected {total} messages ({', '.join(by_nodes)})")
    verdict = "FLAGGED" if health["flagged"] else "ok"
    return f"{verdict}: {'; '.join(parts)}" if parts else "ok: no camera held, nothing skipped"
