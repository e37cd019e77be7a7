"""`skillshot view`: a stored episode becomes an .rrd with cameras, actions, value, control, events, each
series holding the stored values on the dataset's timelines."""

from __future__ import annotations

import numpy as np
from dataset_helpers import new_dataset, write_episode
from rerun.chunk import RrdReader

from services.recorder.visualize import main as view_main
from services.recorder.visualize import write_rrd
from shared.dataset import DatasetReader


def test_view_writes_rrd(tmp_path, capsys):
    root = tmp_path / "ds"
    with new_dataset(root) as w:
        write_episode(w, 6, seed=0)
        write_episode(w, 8, seed=1, frame_extra=lambda t: {"control_source": "regrasp", "segment_index": 0,
                                                           "segment_accepted": True, "value": t / 8}
                      if t >= 4 else {}, judge_verdict={"complete": False})
    out = tmp_path / "view.rrd"
    assert view_main([str(root), "--episode", "1", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000 and "wrote" in capsys.readouterr().out
    summary = RrdReader(str(out)).store().summary()
    for entity in ("camera/front", "action", "state/state", "value", "stage", "intervention", "control", "events",
                   "info"):
        assert f"/episodes/0/000001/{entity} " in summary, entity
    assert "/episodes/0/000000/" not in summary
    assert view_main([str(root), "--episode", "7", "--out", str(out)]) == 1


def _columns(rrd, entity: str) -> dict:
    batches = [chunk.to_record_batch() for chunk in RrdReader(str(rrd)).store().stream()
               if chunk.entity_path == entity]
    assert batches, entity
    rows: dict = {}
    for batch in batches:
        for name in batch.schema.names:
            if name not in ("log_time", "rerun.controls.RowId"):
                rows.setdefault(name, []).extend(batch.column(name).to_pylist())
    order = np.argsort(rows["frame_index"], kind="stable")
    return {name: [values[i] for i in order] for name, values in rows.items()}


def test_view_series_hold_the_stored_values_on_the_dataset_timelines(tmp_path):
    root = tmp_path / "ds"
    with new_dataset(root) as w:
        write_episode(w, 5, seed=0)
        write_episode(w, 8, seed=1, frame_extra=lambda t: {"control_source": "regrasp", "segment_index": 0,
                                                           "segment_accepted": True, "value": t / 8}
                      if t >= 4 else {"control_source": "policy", "value": float("nan")})
    out = tmp_path / "view.rrd"
    write_rrd(root, out, [1])
    episode = DatasetReader(root).load_episode(1, images=False)
    action = _columns(out, "/episodes/0/000001/action")
    assert action["frame_index"] == list(range(8)) and action["index"] == list(range(5, 13))
    assert [t.total_seconds() for t in action["time"]] == [t / 10 for t in range(8)]  # fps 10
    np.testing.assert_allclose(np.array(action["Scalars:scalars"]), episode["action"])
    state = _columns(out, "/episodes/0/000001/state/state")
    np.testing.assert_allclose(np.array(state["Scalars:scalars"]), episode["observation.state"])
    value = _columns(out, "/episodes/0/000001/value")  # the unscored (NaN) frames are left out
    assert value["frame_index"] == [4, 5, 6, 7] and value["Scalars:scalars"] == [[0.5], [0.625], [0.75], [0.875]]
    assert _columns(out, "/episodes/0/000001/intervention")["Scalars:scalars"] == [[0.0]] * 4 + [[1.0]] * 4
    control = _columns(out, "/episodes/0/000001/control")
    assert control["frame_index"] == [0, 4] and control["index"] == [5, 9]
    assert control["TextLog:text"] == [["policy in control"], ["regrasp in control"]]
    events = [text for (text,) in _columns(out, "/episodes/0/000001/events")["TextLog:text"]]
    assert events[0] == "repair segment 0 (regrasp) starts: accepted" and events[-1].startswith("outcome:")
