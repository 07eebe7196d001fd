"""Helper process for test_records: records synthetic results into a real campaign store as fast
as it can until it is killed. Each result carries a trajectory of ROWS rows."""

import sys

from swarmd.supervisor.records import CampaignStore, TrialResult

ROWS = 4000


def result_for(trial_id: int) -> TrialResult:
    traj = [(tick, tick * 0.1, f"r{k}", float(tick), float(k), 0.0, 0.1, 0.0, 0.0, False)
            for tick in range(ROWS // 4) for k in range(4)]
    return TrialResult(success=trial_id % 3 == 0, established=True, time_to_formation_s=10.0,
                       first_detection_s=12.0, detecting_robot="r1", formation_error={"error": 0.1},
                       collisions=0, dropped_messages=0, faults=[], sim_seconds=70.0, wall_seconds=1.0,
                       outcome={"trial": trial_id}, trajectory=traj)


def main(db: str, campaign_id: int) -> None:
    store = CampaignStore(db)
    print("ready", flush=True)
    for trial in store.pending(campaign_id):
        attempt = store.mark_running(trial.id)
        store.record_result(trial.id, result_for(trial.id), attempt)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
