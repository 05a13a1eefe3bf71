"""The original's three Parkour test sets: shipped bytes, 100 tasks of eight columns each, and what
their columns say (PARKOUR.md §11.2)."""

import hashlib

import pytest

from env_service.parkour.tasks import ALL_NAMES, validate_task
from env_service import test_sets
from env_service.test_sets import load_test_set

SHA256 = {  # data/parkour/PROVENANCE.md
    "parkour_walking": "d89ca8498f0cedd12637ae4645ec58880faf04e004b38d1c841fc5633109a42f",
    "parkour_swimming": "755c5c7b3476c56eb12fb81029fe322bce508aeeee55a42c1d682e6e523ca192",
    "parkour_climbing": "7396fc7a24d1f1215758176b0ed51078fd21f58218e4b0fbd743a77de448093f",
}


@pytest.mark.parametrize("name", list(SHA256))
def test_each_set_is_the_shipped_file_with_100_full_tasks(name):
    assert hashlib.sha256(test_sets.test_set_path(name).read_bytes()).hexdigest() == SHA256[name]
    tasks = load_test_set(name)
    assert len(tasks) == 100
    for task in tasks:
        assert set(task) == set(ALL_NAMES)
        assert validate_task(task) == task  # every column is a task parameter the env takes


def test_what_the_columns_say():
    walking, swimming, climbing = (load_test_set(n) for n in SHA256)
    assert {t["terrain_cppn_scale"] for t in walking} == {20.0}
    assert [i for i, t in enumerate(walking) if t["water_level"] > 0] == [28, 88]
    assert all(t["creepers_width"] == t["creepers_height"] == t["creepers_spacing"] == 0 for t in walking)
    assert {t["water_level"] for t in swimming} == {1.0}
    assert [t["terrain_cppn_scale"] for t in swimming] == [20.0] * 58 + [10.0] * 42
    assert {t["terrain_cppn_scale"] for t in climbing} == {10.0}
    assert {t["creepers_width"] for t in climbing[60:]} == {0.25}
    assert all(t["water_level"] <= 0.2 for t in climbing[:60])
    # No task lies fully inside the training bounds: the divisor or the creeper width differ.
    assert not any(t["terrain_cppn_scale"] == 10.0 and t["creepers_width"] == 0.25 and t["water_level"] == 0
                   and -0.35 <= t["cppn_input_0"] <= 0.05 for t in walking)
