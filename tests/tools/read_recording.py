"""Reads a Rerun recording with the Rerun SDK's own reader and prints what it holds as JSON.

Usage: python read_recording.py FILE.rrd [ENTITY ...]

Prints {"recordings": n, "entities": [...], "static": [...],
"frames": {entity: [frame, ...]}, "values": {entity: {column: {frame: [...]}}}},
with "values" filled for the ENTITY paths named on the command line (numeric columns;
every float is given as the integer bit pattern of its IEEE-754 double, so that the
comparison with the values that were logged is exact, not subject to decimal printing).
Used by tests/record.rs to check recordings independently of the code that wrote them.
"""

import json
import struct
import sys

from rerun.experimental import RrdReader

TIME_COLUMNS = {"rerun.controls.RowId", "log_time", "frame", "sensor_time"}


def exact(value):
    """Floats as the bit patterns of their doubles, recursively."""
    if isinstance(value, float):
        return struct.unpack("<Q", struct.pack("<d", value))[0]
    if isinstance(value, list):
        return [exact(v) for v in value]
    return value


def main() -> None:
    path = sys.argv[1]
    wanted = set(sys.argv[2:])
    reader = RrdReader(path)
    recordings = reader.recordings()
    entities, static, frames, values = set(), set(), {}, {}
    for chunk in reader.stream():
        entity = chunk.entity_path
        if entity.startswith("/__"):
            continue
        entities.add(entity)
        if chunk.is_static:
            static.add(entity)
            continue
        batch = chunk.to_record_batch()
        if "frame" not in batch.schema.names:
            continue
        frame_column = batch.column("frame").to_pylist()
        frames.setdefault(entity, set()).update(frame_column)
        if entity not in wanted:
            continue
        for name in batch.schema.names:
            if name in TIME_COLUMNS:
                continue
            rows = batch.column(name).to_pylist()
            per_frame = values.setdefault(entity, {}).setdefault(name, {})
            for frame, row in zip(frame_column, rows):
                if row is not None:
                    per_frame[str(frame)] = exact(row)
    print(
        json.dumps(
            {
                "recordings": len(recordings),
                "entities": sorted(entities),
                "static": sorted(static),
                "frames": {k: sorted(v) for k, v in sorted(frames.items())},
                "values": values,
            }
        )
    )


if __name__ == "__main__":
    main()
