"""benchmarks/buffer_insert.py: both sides' buffers start in the state each case names (room:
half full; full: at capacity) and take the rows where each library puts them, so the timed
inserts are the ones meant. No timings are checked here."""

import jax
import numpy as np
from script_modules import load

bi = load("benchmarks/buffer_insert.py")

CAPACITY, ROWS = 64, 4


def _written(rows_of_data) -> np.ndarray:
    """Indices of the rows with any non-zero value (the buffers start as zeros)."""
    return np.flatnonzero(np.any(np.asarray(rows_of_data) != 0, axis=1))


def test_ours_writes_at_the_ring_index_full_or_not():
    for full, first in ((False, CAPACITY // 2), (True, 0)):
        state, insert = bi._ours(CAPACITY, full)
        state = insert(state, jax.random.PRNGKey(0), ROWS)
        assert list(_written(state.data.obs)) == list(range(first, first + ROWS))
        assert int(state.size) == (CAPACITY if full else CAPACITY // 2 + ROWS)
        assert int(state.write) == first + ROWS


def test_braxs_queue_appends_with_room_and_rolls_when_full():
    state, insert = bi._brax(CAPACITY, False)
    state = insert(state, jax.random.PRNGKey(0), ROWS)
    assert list(_written(state.data)) == list(range(CAPACITY // 2, CAPACITY // 2 + ROWS))
    assert int(state.insert_position) == CAPACITY // 2 + ROWS
    state, insert = bi._brax(CAPACITY, True)
    state = insert(state, jax.random.PRNGKey(0), ROWS)
    # full: the whole buffer moved up by ROWS and the new rows sit at its end
    assert list(_written(state.data)) == list(range(CAPACITY - ROWS, CAPACITY))
    assert int(state.insert_position) == CAPACITY


def test_main_reports_both_sides_both_cases(tmp_path, capsys):
    out = tmp_path / "r.json"
    result = bi.main(["--capacity", str(CAPACITY), "--rows", str(ROWS), "--inserts", "2",
                      "--repeats", "1", "--out", str(out)])
    assert set(result["ms_per_insert"]) == {"ours", "brax"}
    for ms in result["ms_per_insert"].values():
        assert set(ms) == {"room", "full"} and all(v > 0 for v in ms.values())
    printed = capsys.readouterr().out
    # both rows hold the installation env's transition: 234 x 2 + 6 + 3 values
    assert printed.count("    477 ") == 2
    assert out.exists()
