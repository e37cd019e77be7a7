"""`skillshot view`: a stored episode becomes a non-empty .rrd with cameras, actions, value, control, events."""

from __future__ import annotations

from dataset_helpers import new_dataset, write_episode
from rerun.chunk import RrdReader

from services.recorder.visualize import main as view_main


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
