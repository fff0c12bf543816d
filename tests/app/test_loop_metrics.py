"""``/metrics`` carries every loop figure the control process reports (a fake runtime)."""

from __future__ import annotations

import re
from types import SimpleNamespace

from app.runner import LoopStats
from app.server.metrics import Metrics


def _value(text: str, name: str, labels: str) -> float:
    m = re.search(rf"^{re.escape(name)}{re.escape(labels)} ([0-9.e+-]+)$", text, re.M)
    assert m, f"{name}{labels} not in /metrics"
    return float(m.group(1))


def test_metrics_show_lateness_own_cost_misses_and_rate() -> None:
    st = LoopStats()
    st.start(0.0)
    t = 0.0
    for k in range(2000):
        st.cycles += 1
        late = 7.5e-3 if k == 1500 else 2e-5
        if k == 1500:
            st.missed += 7
        t += 1e-3 if k != 1500 else 8e-3
        st.record(late, 1.2e-4, t)
    loop = st.health(1e-3, t)
    proc = SimpleNamespace(state="paused", alive=True, status={"loop": loop})
    old = SimpleNamespace(
        state="stopped", alive=True, status={"loop": {"cycles": 5, "missed_deadlines": 0}}
    )
    # a session whose control process ended (the runtime died under it): not live
    gone = SimpleNamespace(state="running", alive=False, status={"loop": loop})
    rt = SimpleNamespace(sessions={7: proc, 8: old, 9: gone}, faults_total=0, estops_total=0)
    text = Metrics(SimpleNamespace(runtime=rt)).render().decode()
    sid = '{quantile="1",session="7"}'
    assert _value(text, "exorehab_loop_lateness_microseconds", sid) == 7500.0
    assert _value(text, "exorehab_loop_own_cost_microseconds", sid) == 120.0
    assert _value(text, "exorehab_loop_missed_deadlines", '{session="7"}') == 7
    assert _value(text, "exorehab_loop_missed_per_second", '{session="7"}') == 7
    assert 990 <= _value(text, "exorehab_loop_rate_hertz", '{session="7"}') <= 1000
    assert _value(text, "exorehab_loop_cycles", '{session="7"}') == 2000
    assert _value(text, "exorehab_sessions_active", "") == 1
    # an older record without the new figures is shown for what it has
    assert _value(text, "exorehab_loop_cycles", '{session="8"}') == 5
    assert 'exorehab_loop_rate_hertz{session="8"}' not in text
    assert 'session="9"' not in text
