"""Record a motorlab session's two LSL streams from another process (used by test_lsl.py).

    python lsl_inlet.py SOURCE_PREFIX OUT_DIR

Resolves ``SOURCE_PREFIX-haptic`` and ``SOURCE_PREFIX-markers``, writes ``OUT_DIR/ready`` once
both inlets are open, pulls until ``OUT_DIR/stop`` appears (then one more second), and writes
``haptic.npz`` (values, timestamps, channel labels) and ``markers.json`` ([[text, timestamp]]).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pylsl
from pylsl.util import LostError


def main() -> int:
    prefix, out = sys.argv[1], Path(sys.argv[2])
    inlets = {}
    for name in ("haptic", "markers"):
        found = pylsl.resolve_byprop("source_id", f"{prefix}-{name}", timeout=60)
        if not found:
            print(f"no stream {prefix}-{name}", file=sys.stderr)
            return 1
        inlets[name] = pylsl.StreamInlet(found[0], max_buflen=360, recover=False)
        inlets[name].open_stream(timeout=10)
    info = inlets["haptic"].info()
    channels = info.desc().child("channels").child("channel")
    labels, units = [], []
    while not channels.empty():
        labels.append(channels.child_value("label"))
        units.append(channels.child_value("unit"))
        channels = channels.next_sibling()
    (out / "ready").write_text("ready")
    values, stamps, markers = [], [], []
    stop_at = None
    lost: set[str] = set()  # a stream whose outlet closed, after everything it sent
    while (stop_at is None or time.monotonic() < stop_at) and len(lost) < 2:
        try:
            if "haptic" not in lost:
                chunk, ts = inlets["haptic"].pull_chunk(timeout=0.05)
                if ts:
                    values.append(np.asarray(chunk, dtype=float))
                    stamps.append(np.asarray(ts, dtype=float))
        except LostError:
            lost.add("haptic")
        try:
            if "markers" not in lost:
                mchunk, mts = inlets["markers"].pull_chunk(timeout=0.0)
                markers += [[m[0], t] for m, t in zip(mchunk, mts, strict=True)]
        except LostError:
            lost.add("markers")
        if stop_at is None and (out / "stop").exists():
            stop_at = time.monotonic() + 1.0
    np.savez(
        out / "haptic.npz",
        values=np.concatenate(values) if values else np.zeros((0, len(labels))),
        stamps=np.concatenate(stamps) if stamps else np.zeros(0),
        labels=np.asarray(labels),
        units=np.asarray(units),
        nominal_srate=info.nominal_srate(),
    )
    (out / "markers.json").write_text(json.dumps(markers))
    return 0


if __name__ == "__main__":
    sys.exit(main())
