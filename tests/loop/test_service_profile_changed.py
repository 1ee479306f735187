"""A profile changed between two starts of the service on one state: the machine's settings
(target, tolerance, limits, axis) are the profile's of now, what the law learned is kept. They
were the first start's for ever: a com_limit lowered from 0.05 to 0.01 still let the
compensation pass 0.01 with no alarm, and a target moved to 9.445 decided a part measuring
exactly 9.445 as 0.01 off."""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path

import pytest
from support.service import record_text, start_intake, write_profile, write_record

SERVICE = {"settle": 0, "hold_on": ["com_limit"]}


def _first_batch(root: Path, parts: int) -> float:
    """`parts` parts 10 um undersize under com_limit 0.05; the compensation they leave."""
    write_profile(root, service=SERVICE, law_params={"com_limit": 0.05})
    intake = start_intake(root)
    try:
        for part in range(1, parts + 1):
            write_record(intake.inbox, f"{part:06d}.json", record_text(part, "9.425"))
            intake.run()
        return intake.decisions()[-1][3]
    finally:
        intake.close()


@pytest.mark.parametrize(("parts", "limit"), [(3, "0.01"), (3, "0.02"), (5, "0.015")])
def test_a_lowered_com_limit_holds_from_the_next_start(tmp_path, parts, limit):
    com = _first_batch(tmp_path, parts)
    assert com > float(limit)  # the state's compensation is beyond the new limit
    write_profile(tmp_path, service=SERVICE, law_params={"com_limit": float(limit)})
    intake = start_intake(tmp_path)
    try:
        intake.service._check_state()  # what `run` does first, before the first reading
        [alarm] = intake.alarms("com_limit")
        assert f"in force {com:.6g} is beyond law.com_limit {limit}" in alarm
        [changed] = [e["detail"] for e in intake.events("config_changed")]
        assert f"com_limit 0.05 -> {limit}" in changed
        n = parts + 1
        write_record(intake.inbox, f"{n:06d}.json", record_text(n, "9.425"))
        intake.run()
        part, _, action, compensation = intake.decisions()[-1]
        # never a program beyond the new limit: held (the alarm holds), not compensated
        assert part == n and action == "hold" and compensation == com
    finally:
        intake.close()


@pytest.mark.parametrize("desired", ["9.445", "9.43", "9.4351"])
def test_a_moved_target_is_the_one_decided_on(tmp_path, desired):
    _first_batch(tmp_path, 2)
    write_profile(tmp_path, service=SERVICE, law_params={"com_limit": 0.05},
                  process={"desired": float(desired)})
    intake = start_intake(tmp_path)
    try:
        write_record(intake.inbox, "000003.json", record_text(3, desired))
        intake.run()
        error = intake.service.store.final_decisions()[-1].error
        assert Decimal(str(error)) == 0  # on target: the profile's target of now
        [changed] = [e["detail"] for e in intake.events("config_changed")]
        assert f"desired 9.435 -> {desired}" in changed
        # said once: the next start on the same profile has nothing to say
        intake = intake.restart()
        assert intake.events("config_changed") == []
    finally:
        intake.close()
