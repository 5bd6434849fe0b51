"""The run's verdict and the recorder: a recording that stopped early (the step, the error,
what it keeps), one that could not be finalized, and messages the recorder rejected as
another participant's make the run DEGRADED; a recording without a fault changes nothing."""

from __future__ import annotations

from typing import Any

from blade_loop.verdict import recording_fault, run_verdict


def _sim(**extra: Any) -> dict[str, Any]:
    return {"node": "blade_sim", "mode": "lockstep", "steps": 1000, "requested_steps": 1000,
            "open_loop": False, "rejected": {}, **extra}


def _recorder(**extra: Any) -> dict[str, Any]:
    return {"node": "blade_recorder", "stopped": False, "error": None, "stopped_at_step": None,
            "final_error": None, "messages_written": 5000, "hostile": {}, **extra}


def test_a_clean_recording_is_no_reason() -> None:
    assert recording_fault(None) == ""
    assert recording_fault(_recorder()) == ""
    assert run_verdict(_sim(), recorder=_recorder()) == ("OK", [])
    assert run_verdict(_sim(), recorder=None) == ("OK", [])


def test_a_stopped_recording_names_the_step_and_the_error() -> None:
    r = _recorder(stopped=True, stopped_at_step=202, messages_written=908,
                  error="No space left on device (/d/run/run_0.mcap)")
    reason = ("recording stopped at step 202: No space left on device (/d/run/run_0.mcap); "
              "the loop ran on (the recording keeps the 908 messages before it)")
    assert recording_fault(r) == reason
    assert run_verdict(_sim(), recorder=r) == ("DEGRADED", [reason])
    # a recorder process that died without a summary: the step is not known
    died = {"node": "blade_recorder", "stopped": True, "stopped_at_step": None,
            "error": "the recorder process exited with code 1 (boom)"}
    assert recording_fault(died) == ("recording stopped at step ?: the recorder process "
                                     "exited with code 1 (boom); the loop ran on")


def test_a_recording_that_could_not_be_finalized() -> None:
    r = _recorder(final_error="finalizing x.mcap failed: the disk is full")
    assert recording_fault(r) == ("the recording could not be finalized: finalizing x.mcap "
                                  "failed: the disk is full")
    both = _recorder(stopped=True, stopped_at_step=7, error="EIO",
                     final_error="finalizing x.mcap failed")
    assert recording_fault(both) == ("recording stopped at step 7: EIO; the loop ran on; "
                                     "finalizing x.mcap failed")
    assert run_verdict(_sim(), recorder=both)[0] == "DEGRADED"


def test_the_recorders_hostile_rejections_and_banned_writers() -> None:
    r = _recorder(hostile={"unauthenticated": 1, "banned_writer": 40},
                  banned_writers=["0f01"])
    word, reasons = run_verdict(_sim(), recorder=r)
    assert word == "DEGRADED"
    assert len(reasons) == 1
    assert "{'blade_recorder': {'unauthenticated': 1, 'banned_writer': 40}}" in reasons[0]
    assert reasons[0].endswith("; writers banned: 0f01")
