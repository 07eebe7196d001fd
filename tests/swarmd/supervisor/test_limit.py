"""`--limit K` samples across configurations (round robin) for both ways of running a campaign
(execute: processes engine and hardware; execute_batches: the batch engine)."""

from collections import Counter

from swarmd.supervisor.campaign import spread_limit
from swarmd.supervisor.records import CampaignStore
from swarmd.supervisor.spec import load_spec


def test_limit_takes_every_configuration_before_a_second_trial_of_any(tmp_path, small_spec_path):
    spec = load_spec(small_spec_path)  # 4 configurations x 3 repetitions
    with CampaignStore(tmp_path / "l.sqlite") as store:
        cid = store.create_campaign(spec)
        pending = store.pending(cid)
    assert len(pending) == 12
    four = spread_limit(pending, 4)
    assert len({t.config_key for t in four}) == 4 and {t.repetition for t in four} == {0}
    six = Counter(t.config_key for t in spread_limit(pending, 6))
    assert sorted(six.values()) == [1, 1, 2, 2]
    assert len(spread_limit(pending, 50)) == 12
