import numpy as np

from swarmd.supervisor.plan import plan_trials, trial_seed
from swarmd.supervisor.spec import load_spec


def test_seed_is_a_pure_function_of_master_config_repetition():
    a = trial_seed(7, "gaussian/U1/N3/line/D1=0.6", 0)
    assert a == trial_seed(7, "gaussian/U1/N3/line/D1=0.6", 0)
    assert 0 <= a < 2**63
    others = {trial_seed(8, "gaussian/U1/N3/line/D1=0.6", 0), trial_seed(7, "gaussian/U1/N3/line/D1=0.7", 0),
              trial_seed(7, "gaussian/U1/N3/line/D1=0.6", 1)}
    assert a not in others and len(others) == 3


def test_seed_matches_seedsequence_by_hand():
    import hashlib

    key = "filament/U0.6/N3/hyperball/D1=law"
    d = hashlib.sha256(key.encode()).digest()[:16]
    words = tuple(int.from_bytes(d[i:i + 4], "little") for i in range(0, 16, 4))
    lo, hi = np.random.SeedSequence(99, spawn_key=(*words, 4)).generate_state(2, dtype=np.uint32)
    assert trial_seed(99, key, 4) == ((int(hi) << 32) | int(lo)) & (2**63 - 1)


def test_more_repetitions_keep_earlier_seeds(small_spec_path):
    spec = load_spec(small_spec_path)
    few = {(t.config.key, t.repetition): t.seed for t in plan_trials(spec)}
    many = {(t.config.key, t.repetition): t.seed for t in plan_trials(spec.with_repetitions(6))}
    assert all(many[k] == v for k, v in few.items())
    assert len(set(many.values())) == len(many)


def test_paired_seeding_shares_release_draws(small_spec_text, tmp_path):
    p = tmp_path / "paired.toml"
    p.write_text(small_spec_text.replace('repetitions = 3', 'repetitions = 3\nseeding = "paired"'))
    trials = plan_trials(load_spec(p))
    by_rep = {}
    for t in trials:
        by_rep.setdefault(t.repetition, set()).add(t.seed)
    assert all(len(s) == 1 for s in by_rep.values()) and len(by_rep) == 3
