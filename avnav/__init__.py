"""AVNav Lab's client: track a run trained anywhere (SoundSpaces, habitat-lab, your own script)
on an AVNav Lab dashboard.

    import avnav
    with avnav.init(name="crfn-mp3d-s0", config={"fusion": "crfn", "seed": 0}) as run:
        for update in range(num_updates):
            ...
            run.log({"train/spl": spl, "fusion/beta_v": beta_v, "my/loss": loss}, step=frames)
            if run.cancel_requested:  # Cancel clicked on the dashboard
                break

The server is ``url`` (or $AVNAV_URL, with $AVNAV_TOKEN when it has one); without one the run
goes into the local database. Only the standard library is imported: no torch, no simulator.
docs/TRACKING.md says everything.
"""

from ._run import Run, init
from ._sync import sync

__all__ = ["Run", "init", "sync"]
