"""A finished recording is rewritten with its chunks merged and nothing lost."""

import rerun as rr
from rerun.chunk import RrdReader

from hybridpg_mj.record.sinks import compact


def rows(path) -> tuple[int, dict[str, int]]:
    """``(chunks, {entity: rows})`` of a recording file."""
    reader = RrdReader(str(path))
    rec = reader.recordings()[0]
    chunks, counts = 0, {}
    for chunk in reader.stream(store=rec):
        chunks += 1
        counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
    return chunks, counts


def test_compacted_recording_holds_the_same_rows_in_fewer_chunks(tmp_path):
    path = tmp_path / "recording.rrd"
    rec = rr.RecordingStream("compact-test")
    rec.set_sinks(rr.FileSink(str(path)))
    for i in range(60):  # flushed every iteration, as the live recorder does
        rec.set_time("iteration", sequence=i)
        for e in ("a", "b", "c"):
            rec.log(f"curve/{e}", rr.Scalars(float(i)))
        rec.flush(timeout_sec=10.0)
    rec.disconnect()
    chunks_before, before = rows(path)
    assert compact(path)
    chunks_after, after = rows(path)
    assert after == before and before["/curve/a"] == 60
    assert chunks_after < chunks_before / 5
    assert [p.name for p in tmp_path.iterdir()] == ["recording.rrd"]
