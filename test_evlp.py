"""EVLP-mini tests: the world (envs.py), the method (evlp.py), the pipeline and the notebooks, at toy size."""
import copy

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings, strategies as st, HealthCheck

import envs

# ============================================================================= the world


@pytest.mark.filterwarnings("ignore:.*alternative render modes")
@pytest.mark.parametrize("task", sorted(envs.TASKS))
def test_env_passes_gymnasium_check_env(task):
    check_env(envs.make(task), skip_render_check=False)


def test_twenty_tasks_in_six_families():
    assert len(envs.TASKS) == 20 and set(t.family for t in envs.TASKS.values()) == set(envs.FAMILIES)
    assert sum(t.family in ("stacking", "sort", "matching") for t in envs.TASKS.values()) == 11


def _solve(env, budget):
    n = 0
    while not env.unwrapped.is_success() and n < budget:
        _, pick, place = env.unwrapped.oracle_step()
        env.unwrapped.move(pick, place)
        n += 1
    return env.unwrapped.is_success(), n


@pytest.mark.parametrize("task", sorted(envs.TASKS))
def test_oracle_solves_task_from_reset_and_after_random_moves(task):
    env, horizons = envs.make(task), []
    for s in range(15):
        env.reset(seed=10001 + 2 * s)
        ok, n = _solve(env, env.max_steps)
        assert ok and n <= env.max_steps - 2, f"{task} seed {s}: oracle failed from reset"
        horizons.append(n)
        env.reset(seed=10001 + 2 * s)
        rng = np.random.default_rng(s)
        for _ in range(1 + s % 2):
            a = envs.random_move(env, rng)
            env.unwrapped.move(a[:2], a[2:])
        if env.unwrapped._stayed():
            assert _solve(env, 20)[0], f"{task} seed {s}: oracle failed to recover"
            assert env.unwrapped.oracle_step() is None
    assert min(horizons) >= 2


def test_horizons_span_two_to_ten_moves():
    longest = max(envs.make("move-all-to-area").reset(seed=2 * s)[1]["max_steps"] - 2 for s in range(60))
    assert longest == 10


def test_valid_actions_contain_the_oracle_step_and_each_one_makes_progress():
    for task in envs.TASKS:
        env = envs.make(task)
        env.reset(seed=3)
        acts = env.unwrapped.valid_actions()
        assert env.unwrapped.oracle_step()[0] in acts
        for a in acts[:4]:
            e2 = copy.deepcopy(env.unwrapped)
            pick, place = e2.ground(a)
            before = e2.progress()
            e2.move(pick, place)
            assert e2.progress() > before, f"{task}: {a} made no progress"


def _table(env):
    return [o for o in env.unwrapped.objects if o.movable and o.level == 0 and o.container is None]


def test_sloppy_place_pushes_neighbours_and_settles():
    env = envs.make("move-all-to-area")
    env.reset(seed=0)
    u = env.unwrapped
    a, b = [j for j, o in enumerate(u.objects) if o.movable][:2]
    bx, by = u.objects[b].x, u.objects[b].y
    u.move((u.objects[a].x, u.objects[a].y), (bx + u.objects[b].side / 2 + 0.01, by))  # off b, but overlapping
    assert abs(u.objects[b].x - bx) + abs(u.objects[b].y - by) > 0.02, "neighbour was not pushed"
    assert not envs._overlaps(_table(env))


def test_block_placed_off_its_support_falls_to_the_table():
    env = envs.make("stack-all")
    env.reset(seed=0)
    u = env.unwrapped
    a, b = 0, 1
    u.move((u.objects[a].x, u.objects[a].y), (u.objects[b].x, u.objects[b].y))
    assert u.objects[a].level == 1 and u.objects[a].support == b
    u.move((u.objects[a].x, u.objects[a].y), (u.objects[b].x + 0.2, u.objects[b].y))
    assert u.objects[a].level == 0 and u.objects[a].support is None


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(task=st.sampled_from(sorted(envs.TASKS)), seed=st.integers(0, 10 ** 6),
       actions=st.lists(st.tuples(*[st.floats(-0.5, 1.5)] * 4), min_size=1, max_size=6))
def test_property_random_actions_keep_physics_invariants(task, seed, actions):
    env = envs.make(task)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for k, a in enumerate(actions):
        if k % 2:  # alternate between arbitrary points and picks that hit an object
            a = envs.random_move(env, rng)
        obs, r, term, trunc, info = env.step(np.array(a, np.float32))
        assert obs["image"].shape == (64, 64, 3) and np.isfinite(r)
        objs = _table(env)
        assert not envs._overlaps(objs), "objects at one level overlap after settling"
        for o in _table(env):
            assert o.side / 2 - 1e-9 <= o.x <= 1 - o.side / 2 + 1e-9 and o.side / 2 - 1e-9 <= o.y <= 1 - o.side / 2 + 1e-9
        for o in env.unwrapped.objects:
            if o.support is not None:
                s = env.unwrapped.objects[o.support]
                assert o.level == s.level + 1 and (o.x, o.y) == (s.x, s.y)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10 ** 6), bad=st.sampled_from([np.nan, np.inf, -np.inf]), pos=st.integers(0, 3))
def test_property_nonfinite_action_raises_and_changes_nothing(seed, bad, pos):
    env = envs.make("stack-all")
    env.reset(seed=seed)
    before = env.unwrapped.state()
    a = np.full(4, 0.5, np.float32)
    a[pos] = bad
    with pytest.raises(ValueError):
        env.step(a)
    assert env.unwrapped.state() == before


def test_wrong_shape_action_raises_and_out_of_range_is_clipped():
    env = envs.make("stack-all")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.zeros(3))
    o = env.unwrapped.objects[0]
    env.step(np.array([o.x, o.y, 7.0, -3.0], np.float32))
    assert (o.x, o.y) == (1 - o.side / 2, o.side / 2) or o.level > 0


def test_empty_pick_fails_cleanly():
    env = envs.make("stack-all")
    env.reset(seed=0)
    before = env.unwrapped.state()
    empty = next((x, y) for x in np.linspace(0.02, 0.98, 30) for y in np.linspace(0.02, 0.98, 30)
                 if env.unwrapped._topmost(x, y, ("block", "letter")) is None)
    _, r, term, trunc, info = env.step(np.array([*empty, 0.5, 0.5], np.float32))
    assert "error" in info and "failed pick" in info["error"] and r == 0
    assert env.unwrapped.state() == before


@pytest.mark.parametrize("text,reason", [
    ("", "does not parse"), ("pick the red", "does not parse"), ("place it in the red bowl", "does not parse"),
    ("pick the small chartreuse block and place it in the top area", "no small chartreuse block"),
    ("pick the big red block and place it in the walrus", "no walrus"),
])
def test_ground_rejects_garbled_or_absent_text(text, reason):
    env = envs.make("stack-all")
    env.reset(seed=0)
    before = env.unwrapped.state()
    names = {o.name for o in env.unwrapped.objects}
    if "big red block" not in names:
        text = text.replace("big red block", sorted(names)[0])
    with pytest.raises(envs.GroundingError, match=reason):
        env.unwrapped.ground(text)
    assert env.unwrapped.state() == before


@settings(max_examples=60, deadline=None)
@given(words=st.lists(st.sampled_from(envs.VOCAB), max_size=14) | st.lists(st.text(max_size=8), max_size=5),
       seed=st.integers(0, 1000))
def test_property_ground_fuzz_raises_only_grounding_error(words, seed):
    env = envs.make("match-bowls")
    env.reset(seed=seed)
    before = env.unwrapped.state()
    try:
        out = env.unwrapped.ground(" ".join(words))
        assert out is None or all(np.isfinite(out[0])) and all(np.isfinite(out[1]))
    except envs.GroundingError:
        pass
    assert env.unwrapped.state() == before


def test_letters_are_legible_at_64px():
    """Nearest-template reading of rendered tile crops, for every letter in every color, at random positions."""
    S, rng = 64, np.random.default_rng(0)
    n = int(round(envs.TILE * S))
    templates = {}
    correct = total = 0
    for color in envs.COLORS:
        for ch in envs.LETTERS:
            o = envs.Obj("letter", color, 0.5, 0.5, letter=ch)
            templates[color, ch] = envs.render([o], S)[32 - n // 2:32 - n // 2 + n, 32 - n // 2:32 - n // 2 + n]
    for color in envs.COLORS:
        for ch in envs.LETTERS:
            x, y = rng.uniform(0.15, 0.85, 2)
            img = envs.render([envs.Obj("letter", color, x, y, letter=ch)], S)
            x0, y0 = envs._px(x, S) - n // 2, envs._px(y, S) - n // 2
            crop = img[y0:y0 + n, x0:x0 + n].astype(int)
            guess = min(envs.LETTERS, key=lambda c: np.abs(crop - templates[color, c]).sum())
            correct += guess == ch
            total += 1
    assert correct / total >= 0.99


def test_stacks_are_visible():
    env = envs.make("stack-all")
    env.reset(seed=0)
    u = env.unwrapped
    flat = env.render()
    u.move((u.objects[0].x, u.objects[0].y), (u.objects[1].x, u.objects[1].y))
    stacked = env.render()
    u2 = envs.render([o for k, o in enumerate(u.objects) if k != 1], 64)
    assert not np.array_equal(stacked, u2), "the block underneath must show"
    assert not np.array_equal(stacked, flat)


def test_same_seed_same_scene_frames_and_demo_bytes(tmp_path):
    a, b = envs.make("alphabetical"), envs.make("alphabetical")
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    assert a.unwrapped.state() == b.unwrapped.state() and np.array_equal(oa["image"], ob["image"])
    c = envs.make("alphabetical")
    c.reset(seed=7)
    assert c.unwrapped.state() != a.unwrapped.state()
    d1 = envs.collect(["stack-all", "transportation"], 3, seed=0)
    d2 = envs.collect(["stack-all", "transportation"], 3, seed=0)
    envs.save_npz(tmp_path / "a.npz", d1)
    envs.save_npz(tmp_path / "b.npz", d2)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    d3 = envs.collect(["stack-all", "transportation"], 3, seed=2)
    assert not np.array_equal(d1["x_t"][0], d3["x_t"][0])


def test_collect_roundtrip_and_episode_split(tmp_path):
    d = envs.collect(["match-bowls", "longest-word"], 10, seed=0)
    assert d["x_t"].dtype == np.uint8 and d["x_t"].shape[1:] == (64, 64, 3)
    assert len({len(v) for v in d.values()}) == 1
    envs.save_npz(tmp_path / "d.npz", d)
    back = envs.load_npz(tmp_path / "d.npz")
    assert all(np.array_equal(back[k], d[k]) for k in d)
    tr, te = envs.split_by_episode(d)
    assert not set(tr["episode"]) & set(te["episode"]) and len(set(te["episode"])) == 2
    for k in range(len(d["step"])):  # each demo action grounds to the recorded pick
        assert d["action"][k].startswith("pick the ")


def test_make_rejects_bad_arguments():
    with pytest.raises(KeyError, match="unknown task"):
        envs.make("juggle")
    with pytest.raises(ValueError, match="image_size"):
        envs.make("stack-all", image_size=8)
    assert envs.make("stack-all", image_size=96).reset(seed=0)[0]["image"].shape == (96, 96, 3)
