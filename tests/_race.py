"""Helper of tests/test_interrupt.py: two processes start runs on the same folder at the
same instant (a module of its own, so that a spawned child imports only the store)."""

from bayesgran.inference.store import RunInProgressError, open_run

TRIALS = 20


def claim(folder, barrier, outcomes):
    """For each trial: start a run on ``folder/t<trial>/posterior.nc`` when the other
    process does, report ``(trial, "claimed" | "refused")``, and stay alive until both
    have tried (so that the claimer's marker is live while the other checks it)."""
    for trial in range(TRIALS):
        result = folder / f"t{trial}" / "posterior.nc"
        barrier.wait()
        try:
            open_run(result, {})
            outcomes.put((trial, "claimed"))
        except RunInProgressError:
            outcomes.put((trial, "refused"))
        barrier.wait()
