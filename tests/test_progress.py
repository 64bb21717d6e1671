import pytest

import vitrail


def test_progress_reports_stages_in_order(shapes):
    seen = []
    vitrail.optimize(shapes, cell_size=8, progress=lambda s, f: seen.append((s, f)))
    stages = [s for s, _ in seen]
    assert stages.index("initial sites") < stages.index("global step") < stages.index("local step")
    assert all(0.0 <= f <= 1.0 for _, f in seen)
    assert ("local step", 1.0) in seen


def test_cancel_stops_cleanly(shapes):
    def cancel_in_local(stage, fraction):
        return stage != "local step"

    with pytest.raises(vitrail.Cancelled, match="local step"):
        vitrail.optimize(shapes, cell_size=8, progress=cancel_in_local)
