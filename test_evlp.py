"""EVLP-mini tests: the world (envs.py), the method (evlp.py), the pipeline and the notebooks, at toy size."""
import copy
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import example, given, settings, strategies as st, HealthCheck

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


def _permuted(env, perm):
    """The same scene with the objects stored in another order (indices remapped everywhere)."""
    e = copy.deepcopy(env)
    new = {old: i for i, old in enumerate(perm)}
    e.objects = [copy.deepcopy(env.objects[old]) for old in perm]
    for o in e.objects:
        o.support = None if o.support is None else new[o.support]
        o.container = None if o.container is None else new[o.container]
    g = e.goal
    g.named = [new[j] for j in g.named]
    g.towers = [[new[j] for j in t] for t in g.towers]
    g.targets = {new[j]: t for j, t in g.targets.items()}
    remap = lambda k: None if k is None else new[k]
    e._start = [(x, y, lvl, remap(sup), remap(cont)) for x, y, lvl, sup, cont in (env._start[old] for old in perm)]
    return e


def test_oracle_depends_only_on_what_is_visible_not_on_object_indices():
    """Demos must be learnable from pixels: reordering the hidden object list never changes the expert's
    words (ties are broken by the visible order big < small, palette, A-Z). (Frames may differ by the drawing
    order of touching outlines, so they are not compared.)"""
    rng = np.random.default_rng(0)
    for task in envs.TASKS:
        for seed in (1, 5):
            env = envs.BlockWorldEnv(task)
            env.reset(seed=seed)
            for _ in range(2):
                perm = rng.permutation(len(env.objects))
                e2 = _permuted(env, perm)
                assert env.oracle_step()[0] == e2.oracle_step()[0], task
                assert env.valid_actions() == e2.valid_actions(), task
            env.move(*env.oracle_step()[1:])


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


def test_picking_a_covered_block_by_its_rim_carries_its_stack_and_never_makes_a_cycle():
    """A small block on a big one leaves the big block's rim exposed: suction there lifts both. Placing the
    pair onto the small block's old spot or onto another block must not make a block rest on itself
    (this once looped forever in the closed loop)."""
    env = envs.BlockWorldEnv("stack-all")
    env.reset(seed=0)
    big = next(j for j, o in enumerate(env.objects) if o.size == "big")
    small = next(j for j, o in enumerate(env.objects) if o.size == "small")
    other = next(j for j, o in enumerate(env.objects) if j not in (big, small))
    B = env.objects[big]
    env.move((env.objects[small].x, env.objects[small].y), (B.x, B.y))
    assert env.objects[small].support == big
    rim = (B.x + envs.SIZES["big"] / 2 - 0.005, B.y)             # on the big block, off the small one
    env.move(rim, (B.x, B.y))                                     # onto the spot its own rider occupies
    assert env.objects[small].support == big and env.objects[big].support is None
    O = env.objects[other]
    env.move((B.x + envs.SIZES["big"] / 2 - 0.005, B.y), (O.x, O.y))
    assert env.objects[big].support == other and env.objects[small].support == big
    assert (env.objects[big].level, env.objects[small].level) == (env.objects[other].level + 1, env.objects[other].level + 2)
    third = next(j for j, o in enumerate(env.objects) if j not in (big, small, other))
    rim = (B.x + envs.SIZES["big"] / 2 - 0.005, B.y)
    env.move((env.objects[third].x, env.objects[third].y), rim)  # onto the big block's rim: lands on the top
    assert env.objects[third].support == small
    assert env.objects[small].x == env.objects[big].x == O.x and env.progress() >= 0   # progress walks the stacks


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(task=st.sampled_from(sorted(envs.TASKS)), seed=st.integers(0, 10 ** 6),
       actions=st.lists(st.tuples(*[st.floats(-0.5, 1.5)] * 4), min_size=1, max_size=6))
@example(task="alphabetical", seed=0, actions=[(0.0, 0.0, 0.0, 0.0)] * 6)   # once: two tiles dead on one spot
def test_property_random_actions_keep_physics_invariants(task, seed, actions):
    env = envs.make(task)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for k, a in enumerate(actions):
        if k % 3 == 1:  # cycle through arbitrary points, picks that hit an object, picks on a block's rim
            a = envs.random_move(env, rng)
        elif k % 3 == 2:
            o = env.unwrapped.objects[rng.integers(len(env.unwrapped.objects))]
            h = o.side / 2 - 0.004
            a = (o.x + rng.choice([-h, h]), o.y + rng.choice([-h, h]), a[2], a[3])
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
        supports = [o.support for o in env.unwrapped.objects if o.support is not None]
        assert len(supports) == len(set(supports)), "two objects rest directly on one block"


@settings(max_examples=30, deadline=None, derandomize=True)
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


@settings(max_examples=60, deadline=None, derandomize=True)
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
    assert set(te["task"]) == set(tr["task"]) == {"match-bowls", "longest-word"}
    for k in range(len(d["step"])):  # each demo action grounds to the recorded pick
        assert d["action"][k].startswith("pick the ")


def test_visible_objects_name_each_top_object_at_its_drawn_centre():
    """visible_objects(): the movable objects nothing rests on, at the pixel render() draws them (stacked ones
    sit up-left by one shift per level), padded to MAX_OBJECTS; the block underneath a stack is left out."""
    env = envs.make("stack-all").unwrapped
    env.reset(seed=0)
    a, b = env.objects[0], env.objects[1]
    env.move((a.x, a.y), (b.x, b.y))
    names, xy = env.visible_objects()
    img, S = env.render(), env.image_size
    assert len(names) == envs.MAX_OBJECTS and xy.shape == (envs.MAX_OBJECTS, 2) and "" in names
    top = [o for j, o in enumerate(env.objects) if o.movable and not env._above(j)]
    assert names[:len(top)] == [o.name for o in top] and set(names[len(top):]) == {""}
    assert b.name not in names and a.level == 1                                # the covered block is not visible
    for o, (x, y) in zip(top, xy):
        assert tuple(img[int(y * S), int(x * S)]) in (envs.COLORS[o.color], envs.INK)


def test_make_rejects_bad_arguments():
    with pytest.raises(KeyError, match="unknown task"):
        envs.make("juggle")
    with pytest.raises(ValueError, match="image_size"):
        envs.make("stack-all", image_size=8)
    assert envs.make("stack-all", image_size=96).reset(seed=0)[0]["image"].shape == (96, 96, 3)

# ============================================================================= the method (evlp.py)
import torch  # noqa: E402

import evlp  # noqa: E402
import tables  # noqa: E402

def tiny_cfg(**kw):
    base = evlp.replace(evlp.toy_widths(evlp.quick(evlp.Config())), batch=4, samples=8)
    return evlp.replace(base, **kw)


@pytest.fixture(scope="module")
def parts():
    torch.manual_seed(0)
    cfg = tiny_cfg()
    D = evlp.to_tensors(envs.collect(["stack-all", "match-bowls", "alphabetical"], 2, seed=0))
    tok, sem = evlp.Tokenizer(cfg).eval(), evlp.SemanticEncoder(cfg).eval()
    D = evlp.add_image_targets(D, tok, cfg)
    return cfg, D, tok, sem


def test_lfq_bit_order_and_roundtrip():
    q = torch.tensor([1.0, -1.0, 1.0, 1.0]).view(1, 4, 1, 1)      # channel c is bit c (LSB first)
    assert evlp.bits_to_ids(q).item() == 1 + 4 + 8
    ids = torch.randint(0, 2 ** 16, (3, 5, 5))
    assert torch.equal(evlp.bits_to_ids(evlp.ids_to_bits(ids, 16)), ids)


def test_lfq_straight_through_gradient_and_entropy_prefers_used_codebook():
    z = torch.randn(2, 8, 4, 4, requires_grad=True)
    evlp.lfq_quantize(z).sum().backward()
    assert torch.allclose(z.grad, torch.ones_like(z))
    spread = torch.randn(64, 8, 2, 2) * 3                           # many codes, each confident
    collapsed = torch.ones(64, 8, 2, 2) * 3                         # one code
    assert evlp.lfq_entropy_loss(spread, group=8) < evlp.lfq_entropy_loss(collapsed, group=8)


def test_encoder_width_is_its_own_field_the_spatial_encoder_follows_it_and_0_is_the_old_tokenizer(parts):
    cfg, _, _, sem = parts
    torch.manual_seed(0)
    old = evlp.Tokenizer(cfg)
    torch.manual_seed(0)
    same = evlp.Tokenizer(evlp.replace(cfg, tok_enc_width=cfg.tok_width))
    assert all(torch.equal(a, b) for a, b in zip(old.state_dict().values(), same.state_dict().values()))
    wide_cfg = evlp.replace(cfg, tok_enc_width=24)
    wide = evlp.Tokenizer(wide_cfg)
    x = torch.rand(2, 3, cfg.image_size, cfg.image_size)
    assert wide.features(x).shape[1] == wide.out_channels == 24
    assert wide.decoder[0].out_channels == cfg.tok_width                       # the decoder keeps tok_width
    assert wide(x)[0].shape == x.shape
    assert evlp.EVLP(wide_cfg, wide, sem).vision(x).shape == (2, cfg.n_pos, cfg.d_model)


def test_flop_count_matches_hand_counts_for_a_linear_layer_and_cpu_attention(monkeypatch):
    """experiments/profile_steps.py's flops_of: a linear layer's forward + backward is 3 x 2 B n m, and the CPU
    flash-attention kernel, which torch's counter has no formula for, counts as QK^T and AV forward (2 x 2 B h T^2 c)
    plus the five matmuls of its backward."""
    monkeypatch.syspath_prepend(os.path.join(os.path.dirname(os.path.abspath(__file__)), "experiments"))
    from profile_steps import flops_of
    lin, x = torch.nn.Linear(16, 8), torch.randn(5, 16, requires_grad=True)
    assert flops_of(lambda: lin(x).sum().backward()) == 3 * 2 * 5 * 16 * 8
    B, h, T, c = 2, 3, 7, 4
    q = torch.randn(B, h, T, c, requires_grad=True)
    mask = torch.ones(B, 1, T, T, dtype=torch.bool)
    sdpa = lambda: torch.nn.functional.scaled_dot_product_attention(q, q, q, attn_mask=mask)
    assert flops_of(sdpa) == 2 * 2 * B * h * T * T * c
    assert flops_of(lambda: sdpa().sum().backward()) == \
        (2 + 5) * 2 * B * h * T * T * c


def test_profile_train_step_runs_its_loss_under_bfloat16_autocast_only_with_amp(monkeypatch):
    """experiments/profile_steps.py's train_step, which `--only flops --amp` times in both dtypes: the float32 step's
    matmuls stay float32, the amp step's run in bfloat16 (as evlp._loop with --amp true), and both update weights."""
    monkeypatch.syspath_prepend(os.path.join(os.path.dirname(os.path.abspath(__file__)), "experiments"))
    from profile_steps import train_step
    lin, x, seen = torch.nn.Linear(4, 4), torch.randn(3, 4), []

    def loss():
        y = lin(x)
        seen.append(y.dtype)
        return y.float().pow(2).mean()
    w0 = lin.weight.detach().clone()
    train_step(lin, loss)()
    w1 = lin.weight.detach().clone()
    train_step(lin, loss, amp=True)()
    assert seen == [torch.float32, torch.bfloat16]
    assert not torch.equal(w0, w1) and not torch.equal(w1, lin.weight) and lin.weight.dtype == torch.float32


def test_partition_bound_is_lossless_with_one_code_per_patch_and_drops_when_patches_share_codes(monkeypatch):
    monkeypatch.syspath_prepend(os.path.join(os.path.dirname(os.path.abspath(__file__)), "experiments"))
    from tokenizer_budget import partition_bound
    cfg = evlp.Config()
    frames = np.random.default_rng(0).integers(0, 2, (2, 64, 64, 3)).astype(np.uint8) * 255
    V = {"x_next": torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255, "task": np.array(["stack-all"] * 2)}

    class PatchHash:   # a stand-in encoder: the code of a 4 x 4 patch is its index among the distinct patches
        def __init__(self, n_codes):
            self.n_codes = n_codes

        def encode(self, x):
            u8 = evlp.to_u8(x)
            p = u8.reshape(len(u8), 16, 4, 16, 4, 3).transpose(0, 1, 3, 2, 4, 5).reshape(-1, 48)
            ids = np.unique(p, axis=0, return_inverse=True)[1].ravel() % self.n_codes
            return torch.from_numpy(ids).view(len(u8), 16, 16)

    exact, shared = partition_bound(PatchHash(10 ** 9), V, cfg), partition_bound(PatchHash(7), V, cfg)
    assert exact["codes_used"] == exact["distinct_patches"] == 2 * 256 and exact["psnr"] == 100.0
    assert shared["codes_used"] == 7 and shared["psnr"] < 20


def test_lookup_bound_reconstructs_seen_patches_exactly_and_unseen_ones_as_their_nearest_table_patch(monkeypatch):
    monkeypatch.syspath_prepend(os.path.join(os.path.dirname(os.path.abspath(__file__)), "experiments"))
    from tokenizer_budget import lookup_bound
    cfg = evlp.Config()
    to_t = lambda u8: torch.from_numpy(u8).permute(0, 3, 1, 2).float() / 255
    train = np.zeros((1, 64, 64, 3), np.uint8)
    train[0, :4, :4] = 200                                   # the table: the background patch and one bright patch
    seen, unseen = train.copy(), train.copy()
    unseen[0, 8:12, 8:12] = 190                              # not in the table: its nearest entry is the bright patch
    D = {"x_t": to_t(train), "x_next": to_t(train)}
    exact = lookup_bound(D, {"x_next": to_t(seen), "task": np.array(["stack-all"])}, cfg)
    near = lookup_bound(D, {"x_next": to_t(unseen), "task": np.array(["stack-all"])}, cfg)
    assert exact["table_patches"] == 2 and exact["psnr"] == 100.0 and exact["frames_exact"] == 1.0
    assert near["heldout_patches_seen"] == 255 / 256 and near["frames_exact"] == 0.0
    mse = 16 * 3 * 10 ** 2 / (64 * 64 * 3)                  # 16 pixels off by 10 in each channel
    assert abs(near["psnr"] - 10 * np.log10(255 ** 2 / mse)) < 1e-9


def test_word_errors_scene_parts_find_the_oracles_object_on_the_table_in_every_task(monkeypatch):
    """word_errors.py's reading-vs-binding parts: the oracle's own step always names an object of its state's caption,
    whose letter / size and colour are then on the table too; a tile that is not there is not found."""
    monkeypatch.syspath_prepend(os.path.join(os.path.dirname(os.path.abspath(__file__)), "experiments"))
    from word_errors import parts, scene_parts
    for task in envs.TASKS:
        env = envs.BlockWorldEnv(task)
        env.reset(seed=0)
        truth, scene = parts(env.oracle_step()[0]), scene_parts(env.describe())
        assert truth["object"] in [o["object"] for o in scene], task
        assert len(scene) == sum(o.movable for o in env.objects), task   # every block and tile, bowls and zones not
    scene = scene_parts("gray letter C at the center and big red block on the small blue block and red bowl at the top side")
    assert [o["object"] for o in scene] == ["gray letter C", "big red block"]
    assert parts("pick the red letter C and place it at the slot 1")["object"] not in [o["object"] for o in scene]


def test_targets_roundtrip_between_tokenizer_grid_and_planner_positions():
    cfg = tiny_cfg()
    ids = torch.randint(0, 2 ** cfg.tok_bits, (2, cfg.grid, cfg.grid))
    t = evlp.ids_to_targets(ids, cfg)
    assert t.shape == (2, cfg.n_pos, cfg.n_sub) and t.max() < 2 ** cfg.head_bits
    assert torch.equal(evlp.targets_to_ids(t, cfg), ids)


def test_decoder_hidden_layer_reads_each_tokens_bits_alone_and_0_is_the_old_decoder(parts):
    cfg = parts[0]
    mlp = evlp.Tokenizer(evlp.replace(cfg, tok_dec_hidden=40)).eval()
    assert [type(m).__name__ for m in evlp.Tokenizer(cfg).decoder][:2] == ["Conv2d", "ResBlock"]
    assert [m.kernel_size for m in mlp.decoder[:3:2]] == [(1, 1), (1, 1)] and mlp.decoder[0].out_channels == 40
    ids = torch.randint(0, 2 ** cfg.tok_bits, (1, cfg.grid, cfg.grid))
    assert mlp.decode(ids).shape == (1, 3, cfg.image_size, cfg.image_size)
    per_token = mlp.decoder[:3](evlp.ids_to_bits(ids, cfg.tok_bits))             # (1, w, G, G) before the ResBlocks
    other = ids.clone()
    other[0, 0, 0] ^= 1
    changed = (mlp.decoder[:3](evlp.ids_to_bits(other, cfg.tok_bits)) != per_token).any(1)[0]
    assert changed[0, 0] and changed.sum() == 1                                  # the MLP sees one token's bits only


def test_decoder_steps_train_the_decoder_alone_after_the_joint_steps(parts):
    _, D, _, _ = parts
    cfg = tiny_cfg(tok_steps=6)
    runs = {}
    for dec_steps in (0, 4):
        evlp.set_seed(0)
        runs[dec_steps] = evlp.train_tokenizer(evlp.replace(cfg, tok_dec_steps=dec_steps), D, D,
                                               probe=lambda tok: evlp.tokenizer_metrics(tok, D, cfg)["psnr"])
    (joint, m0), (more, m4) = runs[0], runs[4]
    enc = lambda t: [p for n, p in t.state_dict().items() if not n.startswith("decoder")]
    assert all(torch.equal(a, b) for a, b in zip(enc(joint), enc(more)))          # the codes stay the joint steps'
    assert not torch.equal(joint.decoder[0].weight, more.decoder[0].weight)
    assert m4["heldout_curve"][:len(m0["heldout_curve"])] == m0["heldout_curve"]
    assert m4["heldout_curve"][-1] == (10, m4["psnr"]) and [s for s, _ in m4["heldout_curve"]][-5:] == [6, 7, 8, 9, 10]
    assert all(p.requires_grad for p in more.parameters())                        # nothing left frozen for the planner


def test_tokenizer_trains_on_tok_batch_frames_per_step_and_a_resumed_run_checks_it(parts, monkeypatch):
    _, D, _, _ = parts
    seen = []
    real = evlp.reconstruction_loss
    monkeypatch.setattr(evlp, "reconstruction_loss", lambda recon, x, cfg: seen.append(len(x)) or real(recon, x, cfg))
    evlp.train_tokenizer(tiny_cfg(tok_steps=3, tok_batch=5), D, D)
    assert seen == [5, 5, 5]
    assert "tok_batch" in evlp.train_fields("tokenizer") and evlp.Config().tok_batch == 16   # TRAIN_FIELDS: load_ckpt refuses
    with pytest.raises(ValueError, match="tok_batch must be >= 1"):
        evlp.Config(tok_batch=0)


@pytest.mark.parametrize("bits,head", [(24, 8), (18, 9), (32, 8)])
def test_wider_codebooks_roundtrip_and_are_measured_without_a_2_to_the_bits_table(parts, bits, head):
    _, D, _, _ = parts
    cfg = tiny_cfg(tok_bits=bits, head_bits=head)
    ids = torch.randint(0, 2 ** bits, (2, cfg.grid, cfg.grid))
    assert torch.equal(evlp.bits_to_ids(evlp.ids_to_bits(ids, bits)), ids)
    t = evlp.ids_to_targets(ids, cfg)
    assert t.shape[-1] == cfg.n_sub == 4 * bits // head and torch.equal(evlp.targets_to_ids(t, cfg), ids)
    tok = evlp.Tokenizer(cfg).eval()
    m = evlp.tokenizer_metrics(tok, D, cfg)   # a bincount over 2^32 codes would need 32 GiB
    used = torch.unique(tok.encode(D["x_next"]))
    assert m["codes_used"] == len(used) and 1 <= m["perplexity"] <= len(used) + 1e-3


@pytest.mark.parametrize("hidden", [0, 8])
def test_adapter_position_sees_its_g_by_g_tokens_and_one_more_ring_with_a_hidden_layer(parts, hidden):
    cfg, _, tok, sem = parts   # the spatial path alone: the semantic encoder's own 3x3 convs see further
    tower = evlp.VisionTower(evlp.replace(cfg, use_semantic=False, adapter_hidden=hidden), tok, sem)
    x = torch.rand(1, 3, cfg.image_size, cfg.image_size, requires_grad=True)
    tower(x)[0, 0].sum().backward()                   # planner position 0: the top-left corner
    rows, cols = (x.grad.abs().sum((0, 1)) > 0).nonzero(as_tuple=True)
    side = cfg.tok_down * (cfg.group + (hidden > 0))  # pixels per side that reach it
    assert rows.max() + 1 == side and cols.max() + 1 == side


def test_one_pass_k_samples_cost_exactly_one_backbone_forward(parts):
    cfg, D, tok, sem = parts
    model = evlp.EVLP(cfg, tok, sem).eval()
    calls = []
    model.blocks[0].register_forward_hook(lambda *a: calls.append(1))
    b = evlp.batch_of(D, torch.arange(2))
    _, ids = model.plan(b["x_t"], b["instr"], k=8, greedy=False, text=False)
    assert ids.shape == (2, 8, cfg.n_pos, cfg.n_sub) and len(calls) == 1
    calls.clear()
    ar = evlp.EVLP(evlp.replace(cfg, ar=True), tok, sem).eval()
    ar.blocks[0].register_forward_hook(lambda *a: calls.append(1))
    ar.plan(b["x_t"], b["instr"], k=8, greedy=False, text=False)
    assert len(calls) == 1 + cfg.n_pos, "AR needs the prefix plus one forward per image position"


def test_maskgit_decodes_in_t_query_passes_keeping_what_each_pass_decided(parts):
    cfg, D, tok, sem = parts
    b = evlp.batch_of(D, torch.arange(2))
    torch.manual_seed(1)
    mg = evlp.EVLP(evlp.replace(cfg, maskgit_steps=4), tok, sem).eval()
    calls, passes = [], []
    mg.blocks[0].register_forward_hook(lambda *a: calls.append(1))
    inputs = mg._image_inputs
    mg._image_inputs = lambda B, ids=None, frame=None, known=None: (passes.append((ids, known)), inputs(B, ids, frame, known))[1]
    _, ids = mg.plan(b["x_t"], b["instr"], k=3, greedy=False, text=False)
    assert ids.shape == (2, 3, cfg.n_pos, cfg.n_sub) and len(calls) == 1 + 4, "the context once, then T query passes"
    counts = [int(known.sum(1).unique()) for _, known in passes] + [cfg.n_pos]
    assert counts[0] == 0 and counts == sorted(counts) and len(set(counts)) == 5, "a cosine schedule of decided positions"
    for (a, ka), (z, kz) in zip(passes, passes[1:] + [(ids.flatten(0, 1), None)]):
        assert torch.equal(a[ka], z[ka]), "a decided position keeps its sub-ids"
    one = evlp.EVLP(cfg, tok, sem).eval()
    one.load_state_dict(mg.state_dict(), strict=False)   # MaskGIT adds only its input embeddings
    t1 = evlp.EVLP(evlp.replace(cfg, maskgit_steps=1), tok, sem).eval()
    t1.load_state_dict(mg.state_dict())
    for text in (False, True):   # one step decides every position from the bare queries: the one-pass head's argmax
        assert torch.equal(t1.plan(b["x_t"], b["instr"], k=2, text=text)[1], one.plan(b["x_t"], b["instr"], k=2, text=text)[1])
    with pytest.raises(ValueError, match="choose one"):
        evlp.EVLP(evlp.replace(cfg, maskgit_steps=4, ar=True), tok, sem)


def test_maskgit_training_gives_the_queries_a_cosine_share_of_the_true_sub_ids(parts):
    cfg, D, tok, sem = parts
    mg = evlp.EVLP(evlp.replace(cfg, maskgit_steps=4), tok, sem).train()
    torch.manual_seed(0)
    known = evlp.maskgit_training_known(mg, {"tgt_next": torch.zeros(4000, 16, 2, dtype=torch.long)})
    hidden = (~known).sum(1).float()
    expected = np.ceil(np.cos(np.pi / 2 * (np.arange(10 ** 5) + 0.5) / 10 ** 5) * 16).mean()   # E[ceil(cos(pi u / 2) N)]
    assert hidden.min() >= 1 and abs(hidden.mean().item() - expected) < 0.2, "MaskGIT's cosine share hidden"
    b = evlp.batch_of(D, torch.arange(3))
    torch.manual_seed(5)
    loss, img = evlp.sft_loss(mg, b)
    loss.backward()
    torch.manual_seed(5)
    known = evlp.maskgit_training_known(mg, b)                                     # the same draw sft_loss made
    act, _ = mg([b["x_t"]], evlp._task(3, "<plan>", "cpu"), b["instr"], b["act_in"], want_image=False)
    nll = -torch.log_softmax(img, -1).gather(-1, b["tgt_next"][..., None]).squeeze(-1)   # (B, N, S)
    naive = evlp._lm_loss(act, b["act"]) + nll[~known].mean()
    assert known.any() and torch.allclose(loss, naive, atol=1e-5), "the image loss counts the hidden positions only"
    assert mg.sub_embed.weight.grad.abs().sum() > 0, "the given sub-ids enter the queries"
    mg.eval()   # evaluation gives none: the teacher-forced logits are the first pass's
    assert evlp.maskgit_training_known(mg, b) is None
    assert torch.equal(mg([b["x_t"]], evlp._task(3, "<fdm>", "cpu"), act_in=b["act_in"], image_targets=b["tgt_next"])[1],
                       mg([b["x_t"]], evlp._task(3, "<fdm>", "cpu"), act_in=b["act_in"])[1])


def test_sampling_times_reports_batched_and_sequential_ar(parts):
    cfg, _, tok, sem = parts
    t = evlp.sampling_times(cfg, tok, sem, (1, 2), sequential_ar=True)
    keys = {f"{m}_{k}_s" for m in ("onepass", "ar", "maskgit", "decode") for k in (1, 2)} | {"ar_sequential_2_s"}
    assert set(t) == keys and all(v > 0 for v in t.values())
    calls = []   # the timings interleave: every round calls each fn once, so a drifting VM slows all of them alike
    best = evlp._time_rounds({"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}, repeat=3)
    assert calls == ["a", "b"] * 4 and set(best) == {"a", "b"}


def test_bench_quick_writes_every_ratio_from_one_set_of_timings(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)   # no runs/ here: untrained weights (the timings do not depend on them)
    res = evlp.bench(quick_mode=True, out_path=str(tmp_path / "bench.json"))
    assert json.load(open(tmp_path / "bench.json")) == json.loads(json.dumps(res)) and (tmp_path / "bench.png").exists()
    assert res["scaling_k"][1]["onepass_s"] == res["onepass_1_s"] == res["scaling_n"][64]["onepass_s"]
    assert res["scaling_k"][8]["ar_s"] == res["ar_8_s"] and list(res["scaling_n"]) == [16, 64]
    assert res["ar_over_onepass_8"] == res["ar_8_s"] / res["onepass_8_s"] and "weights" not in res
    assert res["maskgit_over_onepass_8"] == res["maskgit_8_s"] / res["onepass_8_s"] == res["scaling_k"][8]["maskgit_s"] / res["onepass_8_s"]
    assert all(v > 0 for v in res["train_samples_per_s"].values()) and res["reward_ms"] > 0


def test_copy_logit_prior_starts_the_head_at_x_t_own_tokens_and_learns_its_gain(parts):
    cfg, D, tok, sem = parts
    model = evlp.EVLP(evlp.replace(cfg, copy_logit=50.0), tok, sem).eval()
    b = evlp.batch_of(D, torch.arange(3))
    _, ids = model.plan(b["x_t"], b["instr"], k=2, greedy=False, text=False)
    own = evlp.ids_to_targets(tok.encode(b["x_t"]), cfg)
    assert torch.equal(ids[:, 0], own) and torch.equal(ids[:, 1], own), "a huge gain must copy x_t's tokens"
    loss, _ = evlp.sft_loss(model.train(), b)
    loss.backward()
    assert model.copy_gain.grad.abs().sum() > 0 and all(p.grad is None for p in model.copy_tok.parameters())
    with pytest.raises(ValueError, match="one-pass"):
        evlp.EVLP(evlp.replace(cfg, copy_logit=1.0, ar=True), tok, sem)


@pytest.mark.parametrize("flags", [{}, {"query_from_image": True}, {"query_locality": 3.0}, {"copy_logit": 4.0}])
def test_plan_matches_teacher_forced_forward_one_pass(parts, flags):
    cfg, D, tok, sem = parts
    torch.manual_seed(3)
    model = evlp.EVLP(evlp.replace(cfg, **flags), tok, sem).eval()
    b = evlp.batch_of(D, torch.arange(3))
    act, ids = model.plan(b["x_t"], b["instr"], k=1, greedy=True, text=True)
    act_in = torch.cat([torch.full((3, 1), evlp.VOCAB.bos), act[:, :-1]], 1)
    _, logits = model([b["x_t"]], evlp._task(3, "<plan>", "cpu"), b["instr"], act_in, image_targets=ids[:, 0])
    assert torch.equal(logits.argmax(-1), ids[:, 0]), "plan() and the training forward build different queries"


def test_subgoal_spread_counts_distinct_subgoals_and_one_for_a_planner_that_ignores_its_input(parts):
    """tables.subgoal_spread, the probe behind "RL only imagines one image": a random planner imagines a different
    image for each of 6 different inputs; with its image head's weights zeroed (the bias alone decides) one."""
    cfg, D, tok, sem = parts
    torch.manual_seed(0)
    planner = evlp.EVLP(cfg, tok, sem).eval()
    b = evlp.batch_of(D, torch.linspace(0, len(D["x_t"]) - 1, 6).long())
    distinct, std = tables.subgoal_spread(planner, tok, b)
    assert distinct == 6 and std > 0.01
    with torch.no_grad():
        planner.img_head.weight.zero_()
    assert tables.subgoal_spread(planner, tok, b) == (1, 0.0)


def test_locality_prior_biases_each_query_toward_its_own_x_t_token_and_learns(parts):
    cfg, D, tok, sem = parts
    model = evlp.EVLP(evlp.replace(cfg, query_locality=3.0), tok, sem)
    N, kinds = cfg.n_pos, [1] * cfg.n_pos + [-1] * 4 + [evlp.QUERY] * cfg.n_pos
    own = model._own_position(kinds, len(kinds), "cpu")
    assert torch.equal(own[-N:, :N], torch.eye(N)) and own.sum() == N, "query i must point at x_t's token i only"
    assert model._own_position(kinds[:-N], len(kinds), "cpu") is None, "a chunk without queries gets no bias"
    evlp.fdm_loss(model, evlp.batch_of(D, torch.arange(4))).backward()
    assert model.locality.grad.abs().sum() > 0, "the bias is a learnable parameter of every layer and head"


def test_attention_probe_reads_uniform_attention_as_uniform_and_a_huge_locality_bias_as_copying(parts, monkeypatch):
    """experiments/pretrain_signal.py's probe recomputes each layer's attention from the model's own inputs and
    mask: with queries and keys zeroed every query spreads evenly over the keys it sees, and a bias of 30 toward
    x_t's token at its own position puts all of its weight there."""
    monkeypatch.syspath_prepend(os.path.join(os.path.dirname(os.path.abspath(__file__)), "experiments"))
    from pretrain_signal import own_position_attention
    cfg, D, tok, sem = parts
    b = evlp.batch_of(D, torch.arange(4))
    flat = evlp.EVLP(cfg, tok, sem)
    for blk in flat.blocks:   # q and k are the first 2 d rows of the fused projection
        blk.attn.qkv.weight.data[:2 * cfg.d_model] = 0
        blk.attn.qkv.bias.data[:2 * cfg.d_model] = 0
    out = own_position_attention(flat, b, cfg)
    assert out["own_position"] == pytest.approx([out["uniform"]] * cfg.n_layer) and out["uniform"] < 0.05
    biased = evlp.replace(cfg, query_locality=30.0)
    out = own_position_attention(evlp.EVLP(biased, tok, sem), b, biased)
    assert min(out["own_position"]) > 0.99 and out["own_is_top"] == [1.0] * cfg.n_layer
    assert out["locality_bias"] == [30.0] * cfg.n_layer


def test_rl_objective_pairs_copies_of_one_planner_to_zero_and_scores_sure_true_tokens_as_their_reconstruction(parts, monkeypatch):
    """experiments/rl_objective.py: two copies of one planner see the same random numbers in every way, so their
    paired difference is exactly 0; image logits (given the true words) sure of the true next tokens score, sampled
    and greedy, the reward of those tokens' reconstruction, row by row across chunks, with entropy 0 and those tokens
    as the argmax; a gain where the start scored lowest lands in the first start quartile, and each row's gain in its
    words verdict; a planner saying the true words is right on every row; a planner imagining x_t
    itself changes no sub-id, one imagining the true next frame as many as it."""
    monkeypatch.syspath_prepend(os.path.join(os.path.dirname(os.path.abspath(__file__)), "experiments"))
    from rl_objective import WAYS, scores, summary, teacher_stats, words_exact
    cfg, D, tok, sem = parts
    b = evlp.batch_of(D, torch.arange(6))
    torch.manual_seed(0)
    model = evlp.EVLP(cfg, tok, sem).eval()
    first, again = scores(model, tok, cfg, b, k=3, chunk=4), scores(copy.deepcopy(model), tok, cfg, b, k=3, chunk=4)
    for w in WAYS:
        assert first[w].shape == (6,) and np.isfinite(first[w]).all(), w
        assert summary(first[w], again[w])["diff"] == 0.0 and summary(first[w], again[w])["diff_se"] == 0.0, w
    start = np.arange(8.0)[::-1]   # a gain only where the start scored lowest lands in the first quartile
    assert summary(np.where(start < 2, 1.0, 0.0), np.zeros(8), start=start)["diff_by_start_quartile"] == [1, 0, 0, 0]
    words = np.array(["both_right", "both_wrong", "split", "both_wrong"])
    assert summary(np.array([1.0, 2, 5, 4]), np.zeros(4), words=words)["diff_by_words"] == {"both_right": 1, "both_wrong": 3}
    right = copy.deepcopy(model)
    right.plan = lambda x, instr, **kw: (b["act"], None)   # says every transition's true words
    assert words_exact(right, b, chunk=6).all()
    right.plan = lambda x, instr, **kw: (b["act"].roll(1, 0), None)   # another transition's words
    assert (words_exact(right, b, chunk=6) == [evlp.VOCAB.decode(a) == evlp.VOCAB.decode(c) for a, c in
                                               zip(b["act"].tolist(), b["act"].roll(1, 0).tolist())]).all()
    truth = evlp.make_reward_fn(tok, cfg)(b["tgt_next"][:, None], b)[:, 0].numpy()
    sure = lambda model, c: (None, 50.0 * torch.nn.functional.one_hot(c["tgt_next"], 2 ** cfg.head_bits).float())
    monkeypatch.setattr(evlp, "sft_loss", sure)
    oracle = scores(model, tok, cfg, b, k=3, chunk=4)
    assert np.allclose(oracle["teacher_sampled"], truth) and np.allclose(oracle["teacher_greedy"], truth)
    stats = teacher_stats(model, b, chunk=4)
    assert (stats["argmax"] == b["tgt_next"].numpy()).all() and stats["entropy"].max() < 1e-6
    assert not np.allclose(first["teacher_greedy"], truth), "an untrained planner's images are not the true ones"
    x_t = evlp.ids_to_targets(tok.encode(b["x_t"]), cfg)
    for image, share in ((x_t, 0.0), (b["tgt_next"], (b["tgt_next"] != x_t).float().mean((1, 2)).numpy())):
        model.plan = lambda x, instr, k=1, **kw: (None, image[:, None].expand(-1, k, -1, -1))   # imagines `image`
        out = scores(model, tok, cfg, b, k=3, chunk=6)
        changed, true = out["changed"], out["true_changed"]
        assert np.allclose(changed, share) and np.allclose(true, (b["tgt_next"] != x_t).float().mean((1, 2)).numpy())


def test_image_logprob_equals_naive_loop():
    torch.manual_seed(0)
    logits = torch.randn(2, 5, 3, 7)
    ids = evlp.onepass_sample(logits, 4)
    logp = evlp.image_logprob(logits, ids)
    naive = torch.zeros(2, 4)
    for b in range(2):
        for k in range(4):
            for n in range(5):
                for s in range(3):
                    naive[b, k] += torch.log_softmax(logits[b, n, s], -1)[ids[b, k, n, s]]
    assert torch.allclose(logp, naive, atol=1e-5)


def test_ar_kv_cache_matches_teacher_forced_forward(parts):
    cfg, D, tok, sem = parts
    torch.manual_seed(1)
    ar = evlp.EVLP(evlp.replace(cfg, ar=True), tok, sem).eval()
    b = evlp.batch_of(D, torch.arange(2))
    _, ids = ar.plan(b["x_t"], b["instr"], k=1, greedy=True, text=True)
    act, _ = ar.plan(b["x_t"], b["instr"], k=1, greedy=True, text=True, image=False)
    act_in = torch.cat([torch.full((2, 1), evlp.VOCAB.bos), act[:, :-1]], 1)
    _, logits = ar([b["x_t"]], evlp._task(2, "<plan>", "cpu"), b["instr"], act_in, image_targets=ids[:, 0])
    assert torch.equal(logits.argmax(-1), ids[:, 0]), "cached greedy decoding disagrees with a full forward"


def test_text_is_causal_and_losses_touch_only_their_tokens(parts):
    cfg, D, tok, sem = parts
    torch.manual_seed(2)
    model = evlp.EVLP(cfg, tok, sem)
    b = evlp.batch_of(D, torch.arange(3))
    act, _ = model([b["x_t"]], evlp._task(3, "<plan>", "cpu"), b["instr"], b["act_in"], want_image=False)
    b2 = dict(b, act_in=b["act_in"].clone())
    b2["act_in"][:, 5:] = evlp.VOCAB.stoi["red"]
    act2, _ = model([b["x_t"]], evlp._task(3, "<plan>", "cpu"), b["instr"], b2["act_in"], want_image=False)
    assert torch.allclose(act[:, :5], act2[:, :5], atol=1e-5) and not torch.allclose(act[:, 5:], act2[:, 5:])
    model.zero_grad()
    evlp.fdm_loss(model, b).backward()
    assert model.lm_head.weight.grad is None or model.lm_head.weight.grad.abs().sum() == 0
    model.zero_grad()
    evlp.idm_loss(model, b).backward()
    assert model.img_head.weight.grad is None or model.img_head.weight.grad.abs().sum() == 0
    assert model.queries.grad is None or model.queries.grad.abs().sum() == 0


def test_caption_loss_reads_x_t_alone_and_trimming_its_padding_changes_nothing(parts):
    cfg, D, tok, sem = parts
    torch.manual_seed(3)
    model = evlp.EVLP(cfg, tok, sem).eval()
    b = evlp.batch_of(D, torch.arange(3))
    assert (b["caption"] != evlp.VOCAB.unk).all()          # the task marker is a slot no caption word uses
    cap = b["caption"]                                      # untrimmed: (B, L_CAPTION)
    cap_in = torch.cat([torch.full_like(cap[:, :1], evlp.VOCAB.bos), cap[:, :-1]], 1)
    act, _ = model([b["x_t"]], torch.full_like(cap[:, :1], evlp.VOCAB.unk), act_in=cap_in, want_image=False)
    naive = torch.nn.functional.cross_entropy(act.flatten(0, 1), cap.flatten(), ignore_index=evlp.VOCAB.pad)
    loss = evlp.caption_loss(model, b)
    assert torch.allclose(loss, naive, atol=1e-5)
    model.zero_grad()
    loss.backward()
    assert model.vision.adapter.weight.grad.abs().sum() > 0 and model.lm_head.weight.grad.abs().sum() > 0
    assert model.img_head.weight.grad is None or model.img_head.weight.grad.abs().sum() == 0


def test_padding_words_do_not_change_the_loss(parts):
    cfg, D, tok, sem = parts
    model = evlp.EVLP(cfg, tok, sem).eval()
    b = evlp.batch_of(D, torch.arange(2))
    base = evlp.sft_loss(model, b)[0]
    pad_pos = b["instr"][0] == evlp.VOCAB.pad
    assert pad_pos.any()
    emb = model.word.weight.data[evlp.VOCAB.pad].clone()
    model.word.weight.data[evlp.VOCAB.pad] += 5.0          # padding content must be invisible
    assert torch.allclose(base, evlp.sft_loss(model, b)[0], atol=1e-5)
    model.word.weight.data[evlp.VOCAB.pad] = emb


def test_rl_step_with_positive_advantage_raises_that_samples_logprob():
    torch.manual_seed(0)
    logits = torch.randn(1, 6, 2, 5, requires_grad=True)
    ids = evlp.onepass_sample(logits.detach(), 4)
    rewards = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    before = evlp.image_logprob(logits, ids)[0, 0].item()
    evlp.rl_loss(evlp.image_logprob(logits, ids), evlp.group_advantages(rewards), 12).backward()
    with torch.no_grad():
        after = evlp.image_logprob(logits - 1.0 * logits.grad, ids)[0, 0].item()
    assert after > before


def test_zero_std_advantages_are_zero_not_nan():
    a = evlp.group_advantages(torch.full((3, 8), 0.7))
    assert torch.isfinite(a).all() and (a == 0).all()


def test_rsft_loss_is_sft_plus_lambda_rl_from_one_forward(parts):
    cfg, D, tok, sem = parts
    model = evlp.EVLP(cfg, tok, sem)
    b = evlp.batch_of(D, torch.arange(2))
    calls = []
    model.blocks[0].register_forward_hook(lambda *a: calls.append(1))
    loss, rewards = evlp.rsft_loss(model, b, evlp.make_reward_fn(tok, cfg), cfg)
    assert len(calls) == 1 and rewards.shape == (2, cfg.samples) and torch.isfinite(loss)


def _frames():
    """Hand-made triples: a red block moves from the left to the right."""
    base = np.full((64, 64, 3), 40, np.uint8)
    x_t = base.copy()
    x_t[10:18, 10:18] = (255, 87, 89)
    x_real = base.copy()
    x_real[40:48, 40:48] = (255, 87, 89)
    wrong_place = base.copy()
    wrong_place[10:18, 44:52] = (255, 87, 89)
    missing = x_t.copy()
    extra = x_real.copy()
    extra[50:58, 5:13] = (78, 121, 167)
    return x_t, x_real, wrong_place, missing, extra


def test_dynamic_reward_ranks_hand_made_predictions():
    x_t, x_real, wrong, missing, extra = _frames()
    r = lambda g: evlp.dynamic_reward(x_t, g, x_real)
    assert r(x_real) > r(wrong) and r(x_real) > r(missing) and r(x_real) > r(extra)
    assert r(x_real) == pytest.approx(1.0)   # two regions (vacated, filled), both matched with IoU 1 and MSE 0
    assert evlp.dynamic_reward(x_t, x_t, x_t) == 1.0                    # both empty: defined as a perfect match


def test_dynamic_reward_against_decoded_x_t_cancels_shared_reconstruction_errors():
    """A lossy decoder's artifact (here a bright patch in every decoded frame) is an imagined move when the decoded
    frame is differenced against the real x_t; against x_t's own decoding it cancels."""
    x_t, x_real, *_ = _frames()
    decode = lambda x: np.where(np.arange(64)[None, :, None] < 6, 255, x).astype(np.uint8)   # artifact: left strip
    plain = evlp.dynamic_reward(x_t, decode(x_real), x_real)
    cancelled = evlp.dynamic_reward(x_t, decode(x_real), x_real, x_t_gen=decode(x_t))
    assert plain < cancelled == pytest.approx(evlp.dynamic_reward(x_t, x_real, x_real))
    assert evlp.dynamic_reward(x_t, x_real, x_real, x_t_gen=x_t) == evlp.dynamic_reward(x_t, x_real, x_real)
    with pytest.raises(ValueError, match="one shape"):
        evlp.dynamic_reward(x_t, x_real, x_real, x_t_gen=np.zeros((32, 32, 3), np.uint8))


@pytest.mark.parametrize("shape", [(64, 64, 3), (37, 53, 3), (4, 4, 3)])
def test_dynamic_reward_finite_on_blank_identical_noisy_odd(shape):
    rng = np.random.default_rng(0)
    blank = np.zeros(shape, np.uint8)
    noisy = rng.integers(0, 256, shape).astype(np.uint8)
    for a, b, c in [(blank, blank, blank), (noisy, noisy, noisy), (blank, noisy, blank), (noisy, blank, noisy),
                    (blank, noisy.astype(np.float32) / 255, blank)]:
        assert np.isfinite(evlp.dynamic_reward(a, b, c))


def test_dynamic_reward_rejects_bad_inputs():
    with pytest.raises(ValueError, match="one shape"):
        evlp.dynamic_reward(np.zeros((64, 64, 3)), np.zeros((32, 32, 3)), np.zeros((64, 64, 3)))
    with pytest.raises(ValueError, match="HxWx3"):
        evlp.dynamic_reward(np.zeros((64, 64)), np.zeros((64, 64)), np.zeros((64, 64)))


def test_compressibility_reward_orders_plain_and_noisy_images():
    flat, noisy = np.full((64, 64, 3), 40, np.uint8), np.random.default_rng(0).integers(0, 256, (64, 64, 3)).astype(np.uint8)
    assert evlp.jpeg_kb(flat) < evlp.jpeg_kb(noisy)


def test_siglip_loss_prefers_matching_pairs():
    e = torch.nn.functional.normalize(torch.randn(8, 16), dim=-1)
    t, b = torch.tensor(np.log(10.0)), torch.tensor(-10.0)
    assert evlp.siglip_loss(e, e, t, b) < evlp.siglip_loss(e, e.roll(1, 0), t, b)


def test_siglip_loss_with_extra_negatives_matches_a_naive_loop():
    img, txt = (torch.nn.functional.normalize(torch.randn(n, 16), dim=-1) for n in (4, 7))   # texts 4..6: negatives only
    t, b = torch.tensor(np.log(10.0), dtype=torch.float32), torch.tensor(-10.0)
    naive = -sum(torch.nn.functional.logsigmoid((1.0 if i == j else -1.0) * (img[i] @ txt[j] * t.exp() + b))
                 for i in range(4) for j in range(7)) / 4
    assert torch.allclose(evlp.siglip_loss(img, txt, t, b), naive)


def test_siglip_loss_with_a_match_matrix_counts_every_duplicate_name_as_positive():
    img, txt = (torch.nn.functional.normalize(torch.randn(n, 16), dim=-1) for n in (5, 3))
    match = torch.tensor([[1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1], [0, 1, 0]], dtype=torch.bool)
    t, b = torch.tensor(np.log(10.0), dtype=torch.float32), torch.tensor(-10.0)
    naive = -sum(torch.nn.functional.logsigmoid((1.0 if match[i, j] else -1.0) * (img[i] @ txt[j] * t.exp() + b))
                 for i in range(5) for j in range(3)) / 5
    assert torch.allclose(evlp.siglip_loss(img, txt, t, b, match), naive)
    assert torch.equal(evlp.siglip_loss(img[:3], txt, t, b), evlp.siglip_loss(img[:3], txt, t, b, torch.eye(3, 3) > 0))


def test_region_loss_pairs_each_object_feature_with_its_name_and_training_names_the_tiles():
    """region_siglip_loss reads the feature at each object's centre (padding rows ignored) against each distinct
    name once; a few steps of it on a handful of frames name their objects better than chance."""
    d = envs.collect(["alphabetical"], 2, seed=0)
    D = evlp.to_tensors(d)
    names = D["obj_name"]
    assert names.shape == (len(d["x_t"]), envs.MAX_OBJECTS, evlp.L_NAME)
    assert ((names == evlp.VOCAB.pad).all(-1) == torch.from_numpy(d["obj_name"] == "")).all()
    assert evlp.VOCAB.decode(names[0, 0].tolist()) == d["obj_name"][0, 0]
    cfg = tiny_cfg(sem_region_weight=1.0)
    torch.manual_seed(0)
    sem = evlp.SemanticEncoder(cfg)
    with pytest.raises(AttributeError):
        evlp.SemanticEncoder(tiny_cfg()).region_proj
    _, loss = evlp.region_siglip_loss(sem, D["x_t"][:4], D["obj_xy"][:4], names[:4])
    moved = D["obj_xy"][:4].clone()
    moved[names[:4, :, 0] == evlp.VOCAB.pad] = 0.9                              # padding rows: anywhere, no effect
    assert torch.allclose(loss, evlp.region_siglip_loss(sem, D["x_t"][:4], moved, names[:4])[1])
    opt = torch.optim.Adam(sem.parameters(), lr=3e-3)
    for _ in range(60):
        opt.zero_grad()
        evlp.region_siglip_loss(sem, D["x_t"], D["obj_xy"], names)[1].backward()
        opt.step()
    m = evlp.semantic_metrics(sem.eval(), D, cfg)
    assert m["region_names"] > 5 and m["region_top1"] > 2.0 / m["region_names"]
    with pytest.raises(ValueError, match="obj_name"):
        evlp.train_semantic(cfg, {k: v for k, v in D.items() if not k.startswith("obj_")})


def test_swap_one_word_changes_one_letter_or_colour_word_into_another():
    tile, block = "pink letter G at the top side and gray letter H at the center", "big red block at the center"
    ids = evlp._encode_texts([tile, block] * 20, evlp.L_CAPTION)
    out = evlp.swap_one_word(ids, torch.Generator().manual_seed(0))
    letters, colours = set(envs.LETTERS), set(envs.COLORS)
    for a, b in zip(ids.tolist(), out.tolist()):
        diff = [(evlp.VOCAB.itos[x], evlp.VOCAB.itos[y]) for x, y in zip(a, b) if x != y]
        assert len(diff) == 1 and diff[0][0] != diff[0][1]
        kind = letters if diff[0][0] in letters else colours
        assert diff[0][1] in kind and (kind is letters) == ("letter" in evlp.VOCAB.decode(a))
    with pytest.raises(ValueError, match="no letter and no colour"):
        evlp.swap_one_word(evlp._encode_texts(["a block"], evlp.L_CAPTION))


@pytest.mark.parametrize("mode", ["language", "image", "multimodal", "instruction"])
def test_policy_heatmaps_and_loss(parts, mode):
    cfg, D, tok, sem = parts
    pol = evlp.Policy(cfg, mode)
    b = evlp.batch_of(D, torch.arange(3))
    loss = evlp.policy_loss(pol, b)
    loss.backward()
    pick, place = pol.act(b["x_t"], b["x_next"], b["act"])
    assert torch.isfinite(loss) and pick.shape == (3, 2) and ((0 <= pick) & (pick <= 1)).all()


def test_coordinate_channels_let_the_policy_tell_positions_of_a_uniform_table_apart(parts):
    cfg, D, tok, sem = parts
    blank, text = torch.full((1, 3, 64, 64), 0.5), D["act"][:1]
    for coords in (False, True):
        torch.manual_seed(0)
        pol = evlp.Policy(evlp.replace(cfg, image_size=64, policy_coords=coords), "language")
        logits = pol(blank, blank, text, torch.zeros(1, 1, 64, 64)).view(64, 64)
        a, b = logits[16:40, 16:40], logits[20:44, 20:44]   # beyond the padding's reach; 4 px (the net's stride) apart
        assert torch.allclose(a, b, atol=1e-6) != coords


def test_generated_goals_are_the_planners_teacher_forced_subgoals_and_the_policy_trains_on_them(parts):
    """policy_goal="generated": each row's goal is the decoded argmax of the planner's image logits given the demo's
    own words (the SFT pass), and policy_loss reads b["goal"] in place of x_next."""
    cfg, D, tok, sem = parts
    model = evlp.EVLP(cfg, tok, sem).eval()
    goals = evlp.generated_goals(model, tok, D, cfg, batch=5)
    assert goals.shape == D["x_next"].shape and 0 <= goals.min() and goals.max() <= 1
    b = evlp.batch_of(D, torch.arange(3))
    with torch.no_grad():
        _, img = evlp.sft_loss(model, b)
    assert torch.allclose(goals[:3], tok.decode(evlp.targets_to_ids(img.argmax(-1), cfg)), atol=1e-5)
    pol = evlp.Policy(cfg, "image")
    assert evlp.policy_loss(pol, {**b, "goal": goals[:3]}) != evlp.policy_loss(pol, b)
    assert evlp.policy_loss(pol, {**b, "goal": b["x_next"]}) == evlp.policy_loss(pol, b)
    # "mixed": each row keeps the generated subgoal or its true next frame, by a coin of its own seed
    mixed = evlp.generated_goals(model, tok, D, evlp.replace(cfg, policy_goal="mixed"), batch=5)
    is_gen = (mixed == goals).flatten(1).all(1)
    is_true = (mixed == D["x_next"]).flatten(1).all(1)
    assert (is_gen | is_true).all() and 0.2 < is_gen.float().mean() < 0.8 and (~is_gen & is_true).any()
    assert torch.equal(mixed, evlp.generated_goals(model, tok, D, evlp.replace(cfg, policy_goal="mixed"), batch=5))


def test_policy_training_logs_its_heldout_probe_nine_times_along_the_schedule(parts):
    cfg, D, tok, sem = parts
    cfg = evlp.replace(cfg, policy_steps=16)
    pol, m = evlp.train_policy(cfg, "language", D, probe=lambda p: evlp.policy_metrics(p, D, cfg))
    assert [s for s, _ in m["heldout_curve"]] == list(range(0, 17, 2))
    assert m["heldout_curve"][-1][1] == evlp.policy_metrics(pol, D, cfg)   # the last probe is the trained policy's
    assert "heldout_curve" not in evlp.train_policy(cfg, "language", D)[1]


def test_a_misspelt_choice_or_shapes_that_do_not_divide_fail_before_any_stage_trains(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for field, bad in (("policy", "multi"), ("policy_goal", "gen"), ("reward", "dynamc")):
        with pytest.raises(ValueError, match=f"{field} must be one of"):
            evlp.Config(**{field: bad})
        with pytest.raises(SystemExit, match=f"{field} must be one of"):
            evlp.main([f"--{field}", bad, "--name", "never"])
    for goal in ("generated", "mixed"):
        with pytest.raises(ValueError, match="one-pass"):
            evlp.Config(policy_goal=goal, ar=True)
    for bad, match in (({"tok_bits": 20}, "tok_bits .20. must be a multiple of head_bits"),   # 4 bits would be lost
                       ({"image_size": 60, "tok_down": 8}, "image_size"), ({"n_head": 3}, "d_model"),
                       ({"group": 3}, "multiple of group"), ({"batch": 0}, "batch must be >= 1"),
                       ({"eval_episodes": 0}, "eval_episodes must be >= 1"), ({"sft_steps": -1}, "sft_steps must be >= 0")):
        with pytest.raises(ValueError, match=match):
            evlp.Config(**bad)
        with pytest.raises(SystemExit, match=match):
            evlp.main([*(f"--{k}={v}" for k, v in bad.items()), "--name", "never"])
    assert evlp.Config(tok_bits=24).n_sub == 12 and evlp.Config(tok_bits=18, head_bits=9).n_sub == 8
    assert not os.path.exists("runs")   # nothing was written


def test_every_config_field_is_documented_and_help_shows_it(capsys):
    docs = evlp._field_help()
    assert set(docs) == {f.name for f in evlp.fields(evlp.Config)} and all(docs.values())
    assert docs["query_locality"].endswith("at its own grid position (a locality prior)")   # a comment's second line
    assert "App. E" not in docs["copy_logit"]   # ... and not the next section's header
    with pytest.raises(SystemExit):
        evlp.main(["--help"])
    assert "planner peak learning rate (AdamW, 3% warmup" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [(["fig6", "--seeds", "0,x"], "comma-separated integers"),
                                           (["compressibility", "--seed", "2"], "trains at each of --seeds"),
                                           (["ablations_lr1e3", "--systems", "Z"], "ablations_lr1e3 has A_full")])
def test_table_command_line_errors_are_clear(argv, message, capsys):
    with pytest.raises(SystemExit):
        evlp.main(argv)
    assert message in capsys.readouterr().err


def test_checkpoint_errors_are_clear(tmp_path, parts):
    cfg, D, tok, sem = parts
    path = str(tmp_path / "tok.pt")
    evlp.save_ckpt(path, {"tokenizer": tok}, cfg, {"psnr": 1.0})
    assert evlp.load_ckpt(path, {"tokenizer": evlp.Tokenizer(cfg)}, cfg, "tokenizer") == {"psnr": 1.0}
    with pytest.raises(ValueError, match="another config"):
        evlp.load_ckpt(path, {"tokenizer": evlp.Tokenizer(cfg)}, evlp.replace(cfg, tok_width=8), "tokenizer")
    data = open(path, "rb").read()
    open(path, "wb").write(data[: len(data) // 2])
    with pytest.raises(RuntimeError, match="corrupt or truncated"):
        evlp.load_ckpt(path, {"tokenizer": tok}, cfg, "tokenizer")


def test_loss_trace_is_deterministic_for_a_seed_and_a_probe_leaves_it_alone(parts):
    cfg, D, tok, sem = parts
    def trace(seed, probe=None):
        torch.manual_seed(seed)
        t = evlp.Tokenizer(cfg)
        draw = evlp._sampler(len(D["x_t"]), 8, seed)
        return evlp._loop(t, 16, 1e-3, "t", lambda s: evlp.tokenizer_loss(t, D["x_t"][draw()], cfg)[0], cfg,
                          probe=probe and (lambda: evlp.tokenizer_loss(t, D["x_t"][:4], cfg)[0].item()))
    plain, probed = trace(0), trace(0, probe=True)
    assert plain[0] == trace(0)[0] and plain[0] != trace(1)[0] and plain[1] == []
    assert probed[0] == plain[0] and [s for s, _ in probed[1]] == [0, 2, 4, 6, 8, 10, 12, 14, 16]


def test_amp_runs_training_steps_in_bfloat16_and_keeps_float32_weights(parts):
    """--amp true: the convolutions of a training step compute in bfloat16 under autocast, the weights and their
    updates stay float32, and the loss trace differs from float32's (other rounding) yet stays finite; the planner's
    attention runs in bfloat16 with amp_attention, in float32 without."""
    cfg, D, tok, sem = parts
    def trace(amp):
        torch.manual_seed(0)
        t, seen = evlp.Tokenizer(cfg), []
        t.decoder[0].register_forward_hook(lambda m, i, o: seen.append(o.dtype))
        draw = evlp._sampler(len(D["x_t"]), 8, 0)
        losses, _ = evlp._loop(t, 6, 1e-3, "t", lambda s: evlp.tokenizer_loss(t, D["x_t"][draw()], cfg)[0],
                               evlp.replace(cfg, amp=amp))
        return losses, set(seen), {p.dtype for p in t.parameters()}
    (fp32, seen32, w32), (bf16, seen16, w16) = trace(False), trace(True)
    assert seen32 == {torch.float32} and seen16 == {torch.bfloat16}
    assert w32 == w16 == {torch.float32}
    assert np.isfinite(bf16).all() and bf16 != fp32
    assert "amp" in evlp.train_fields("tokenizer") and "amp_attention" in evlp.train_fields("planner_sft")
    # the planner: its linear layers in bfloat16; attention too (amp_attention), or float32 as sessions 47-68 trained
    for amp_attention, dtype in ((True, torch.bfloat16), (False, torch.float32)):
        model, seen = evlp.EVLP(evlp.replace(cfg, amp=True, amp_attention=amp_attention), tok, sem), {}
        model.blocks[0].attn.proj.register_forward_hook(lambda m, i, o: seen.update(attention=i[0].dtype))
        model.blocks[0].mlp[0].register_forward_hook(lambda m, i, o: seen.update(mlp=o.dtype))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss = evlp.sft_loss(model, evlp.batch_of(D, torch.arange(4)))[0]
        loss.backward()
        assert seen == {"attention": dtype, "mlp": torch.bfloat16} and torch.isfinite(loss)


def test_bfloat16_attention_matches_the_fused_float32_kernel_and_never_attends_a_masked_key():
    """amp_attention's explicit bfloat16 matmuls under autocast give the fused float32 kernel's output to bfloat16's
    precision, with the causal + segment block mask and padded keys; outside autocast the fused kernel runs as before;
    a value on a masked key cannot leak into any output."""
    torch.manual_seed(0)
    att = evlp.Attention(32, 4, amp_attention=True)
    x = torch.randn(3, 10, 32)
    valid = torch.ones(3, 10, dtype=torch.bool)
    valid[1, 7:] = False   # padded keys
    mask = evlp.block_mask([1, 1, 1, -1, -1, -1, evlp.QUERY, evlp.QUERY, -1, -1], valid)
    ref = evlp.Attention.forward(att, x, mask)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = att(x, mask)
    assert y.dtype == torch.bfloat16 and (y.float() - ref).abs().max() < 0.05
    with torch.no_grad():
        fused = torch.nn.functional.scaled_dot_product_attention(
            *att.qkv(x).view(3, 10, 3, 4, 8).permute(2, 0, 3, 1, 4), attn_mask=mask)
    assert torch.allclose(ref, att.proj(fused.transpose(1, 2).reshape(3, 10, 32)))   # no autocast: the fused kernel
    x2 = x.clone()
    x2[1, 8] += 100.0   # a padded key of row 1: its value must not reach any of row 1's outputs
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y2 = att(x2, mask)
    assert torch.equal(y2[1, :8], y[1, :8]) and torch.equal(y2[0], y[0])
    cfg = evlp.Config()
    old = evlp.asdict(evlp.replace(cfg, amp=True))
    del old["amp_attention"]   # an autocast run of sessions 47-68: float32 attention
    assert evlp.config_from_dict(old).amp_attention is False
    assert evlp.config_from_dict(evlp.asdict(evlp.replace(cfg, amp=True))).amp_attention is True
    # a float32 run attends in float32 whatever the field says, so runs stored before it match today's float32 config
    assert evlp.config_diff(evlp.asdict(evlp.replace(cfg, amp=False, amp_attention=False)), evlp.replace(cfg, amp=False)) == {}


class _RandomTextSystem(evlp.System):
    def act(self, frames, instructions, still=None):
        rng = np.random.default_rng(len(frames))
        texts = [" ".join(rng.choice(envs.VOCAB, 8)) for _ in frames]
        return texts, None, None, None


def test_closed_loop_survives_a_garbage_planner():
    res = evlp.evaluate(_RandomTextSystem("garbage", tiny_cfg(), actor="oracle"), tasks=["stack-all", "alphabetical"],
                        episodes=2, progress=False)
    assert res["sr_mean"] == 0.0 and res["per_task"]["stack-all"]["grounding_errors"] > 0


class _FixedTextSystem(evlp.System):
    """Says one ungroundable plan every step and records what the loop tells it."""
    def act(self, frames, instructions, still=None):
        self.seen = getattr(self, "seen", []) + [still.copy()]
        return ["pick nothing"] * len(frames), None, None, None


def test_closed_loop_tells_the_system_which_rows_last_moved_nothing():
    sys_ = _FixedTextSystem("stuck", tiny_cfg(), actor="oracle")
    res = evlp.evaluate(sys_, tasks=["stack-all"], episodes=2, progress=False)
    assert not sys_.seen[0].any() and all(s.all() for s in sys_.seen[1:]) and len(sys_.seen) > 2
    assert res["per_task"]["stack-all"]["noop_failed"] == res["noop_failed"] == 1.0 and res["sr_mean"] == 0.0
    assert res["undo_failed"] == res["progress_failed"] == 0.0


def test_failed_steps_split_into_moved_nothing_undone_and_progress():
    """Random pick/place on two tasks: every failed episode's step is counted once at most, in one of the three."""
    class RandomActs(evlp.System):
        def act(self, frames, instructions, still=None):
            rng = np.random.default_rng(int(frames.sum()) % 1000)
            return None, None, rng.random((len(frames), 2)), rng.random((len(frames), 2))
    res = evlp.evaluate(RandomActs("random", tiny_cfg()), tasks=["stack-all", "move-all-to-area"], episodes=3,
                        progress=False)
    for v in res["per_task"].values():
        if v["sr"] < 1:
            parts = [v[k] for k in evlp.FAILED_STEPS]
            assert all(0 <= p <= 1 for p in parts) and sum(parts) <= 1 + 1e-9 and parts[0] > 0


def test_on_step_sees_every_step_and_step_errors_classifies_words_picks_and_outcomes(monkeypatch):
    """evaluate's on_step hook: one call per step, with a copy of the env before it whose gain adds up to the episode's
    progress; step_errors.py's classes on hand-made steps (the oracle's own step, a missing tile, a covered block, a
    target that cannot take the object, broken text; picks of the words' object, nothing, an object not named) and
    its replay of a step with another goal, which leaves the env as it was."""
    monkeypatch.syspath_prepend(os.path.join(os.path.dirname(os.path.abspath(__file__)), "experiments"))
    from step_errors import pick_class, replay_with_goal, words_class
    class RandomActs(evlp.System):
        def act(self, frames, instructions, still=None):
            rng = np.random.default_rng(int(frames.sum()) % 1000)
            return None, None, rng.random((len(frames), 2)), rng.random((len(frames), 2))
    seen, final = [], {}
    def on_step(task, episode, before, after, text, action, gain, moved):
        assert before is not after and before.steps + 1 == after.steps and text is None
        assert moved == (not np.array_equal(before.render(), after.render()))
        seen.append((task, episode, gain))
        final[task, episode] = after
    evlp.evaluate(RandomActs("random", tiny_cfg()), tasks=["stack-all", "move-color-to-zone"], episodes=3,
                  progress=False, on_step=on_step)
    assert len(seen) == sum(e.steps for e in final.values()) and len(final) == 6
    for (task, episode), e in final.items():
        start = envs.BlockWorldEnv(task)
        start.reset(seed=10001 + 2 * episode)   # evaluate's test seeds
        assert abs(sum(g for t, i, g in seen if (t, i) == (task, episode)) - (e.progress() - start.progress())) < 1e-9
    env = envs.BlockWorldEnv("move-color-to-zone")
    env.reset(seed=1)
    text, pick, _ = env.oracle_step()
    assert words_class(env, text) == ("exact", True) and pick_class(env, text, np.array([*pick, 0.5, 0.5])) == "words_object"
    assert words_class(env, "pick the red letter Q and place it at the slot 1") == ("no_object", False)
    obj = envs.ACTION_RE.match(text)["obj"]
    assert words_class(env, f"pick the {obj} and place it on the {obj}") == ("bad_target", False)
    assert words_class(env, "pick the red") == ("unparsable", False)
    assert words_class(env, "done") == ("wrong", False)
    stack = envs.BlockWorldEnv("stack-all")
    stack.reset(seed=0)
    step = stack.oracle_step()
    top, below = envs.ACTION_RE.match(step[0])["obj"], envs.ACTION_RE.match(step[0])["tgt"]
    stack.step(np.array([*step[1], *step[2]], np.float32))
    assert words_class(stack, f"pick the {below} and place it on the {top}") == ("covered", False)
    empty = next(np.array([x, y, 0.5, 0.5]) for x in np.linspace(0.05, 0.95, 19) for y in np.linspace(0.05, 0.95, 19)
                 if env._topmost(x, y, kinds=("block", "letter")) is None)
    assert pick_class(env, text, empty) == "nothing" and pick_class(env, text, None) == "nothing"
    class Fixed:   # a stand-in policy that acts one fixed pick-and-place
        def __init__(self, a):
            self.a = torch.tensor(np.asarray(a, np.float32))[None]
        def act(self, x, goal, words):
            return self.a[:, :2], self.a[:, 2:]
    goal = torch.zeros(1, 3, 64, 64)
    assert replay_with_goal(env, Fixed([*pick, *env.oracle_step()[2]]), goal, text)
    assert not replay_with_goal(env, Fixed(empty), goal, text) and env.oracle_step()[0] == text   # env untouched
    other = [o for j, o in enumerate(env.objects) if o.movable and j not in env.goal.named]   # the other colours
    assert other and pick_class(env, text, np.array([other[0].x, other[0].y, 0.5, 0.5])) == "unnamed"


def test_retry_samples_only_the_plans_whose_last_step_moved_nothing(parts):
    """plan(resample=...): rows marked sample their words (without words: their image), the rest stay greedy;
    System(retry=True) samples reproducibly and, told nothing stuck, acts as the greedy system; System(retry_pick=True)
    samples the stuck rows' picks instead."""
    cfg, D, tok, sem = parts
    torch.manual_seed(0)
    model = evlp.EVLP(cfg, tok, sem).eval()
    b = evlp.batch_of(D, torch.arange(6))
    for text in (True, False):
        act, ids = model.plan(b["x_t"], b["instr"], text=text)
        mark = torch.tensor([False, True] * 3)
        a2, i2 = model.plan(b["x_t"], b["instr"], text=text, resample=mark)
        changed = (a2 != act).any(1) if text else (i2 != ids).flatten(1).any(1)
        assert not changed[~mark].any() and changed[mark].all(), text
    frames = evlp.to_u8(b["x_t"])
    instr = [evlp.VOCAB.decode(i) for i in b["instr"].tolist()]
    pol = evlp.Policy(cfg, "multimodal").eval()
    still = np.array([False, True] * 3)
    runs = [evlp.System("r", cfg, tok, model, pol, retry=r).act(frames, instr, s)
            for r, s in ((False, still), (True, still), (True, still), (True, None))]
    assert runs[1][0] == runs[2][0]   # two fresh retry systems draw the same samples
    assert runs[3][0] == runs[0][0] and [t for t, s in zip(runs[1][0], still) if not s] == \
        [t for t, s in zip(runs[0][0], still) if not s]
    assert [t for t, s in zip(runs[1][0], still) if s] != [t for t, s in zip(runs[0][0], still) if s]
    # retry_pick: the words stay greedy; the stuck rows sample their pick from the policy's heatmap, reproducibly
    picky = [evlp.System("r", cfg, tok, model, pol, retry_pick=True).act(frames, instr, still) for _ in range(2)]
    assert picky[0][0] == runs[0][0] and np.array_equal(picky[0][2], picky[1][2])
    moved = (picky[0][2] != runs[0][2]).any(1)
    assert not moved[~still].any() and moved[still].all()
    assert np.array_equal(picky[0][3][~still], runs[0][3][~still])


@pytest.fixture
def verifiers(monkeypatch):
    """experiments/verifiers.py (not in the paper): the scorers of K candidates and the VerifyingSystem."""
    monkeypatch.syspath_prepend(os.path.join(os.path.dirname(os.path.abspath(__file__)), "experiments"))
    import verifiers
    return verifiers


def test_word_candidates_keep_the_greedy_words_first_and_imagine_each_ones_subgoal(parts, verifiers):
    """word_candidates' first candidate is plan()'s greedy words, the others samples; imagined_subgoals gives each
    candidate's argmax subgoal image given its words (subgoal_candidates' first image, row by row) and the planner's
    log P(words | x_t, g) (a naive per-word loop agrees); System(verify_words=K) executes the best-scored candidate's
    words and image by each scorer, the same on a rerun, and refuses to combine with verify, retry or no words (and
    the policy scorer without a learned policy)."""
    cfg, D, tok, sem = parts
    torch.manual_seed(4)
    model = evlp.EVLP(cfg, tok, sem).eval()
    b = evlp.batch_of(D, torch.arange(5))
    act, _ = model.plan(b["x_t"], b["instr"], image=False)
    words = verifiers.word_candidates(model, b["x_t"], b["instr"], 4)
    assert words.shape == (5, 4, act.shape[1]) and torch.equal(words[:, 0], act)
    assert not torch.equal(words[:, 1:], act[:, None].expand(-1, 3, -1))   # the samples differ somewhere
    goal, logp = verifiers.imagined_subgoals(model, tok, b["x_t"], b["instr"], words)
    assert goal.shape == (5, 4, 3, 64, 64) and logp.shape == (5, 4)
    for r, j in ((0, 0), (3, 2)):
        x, instr, w = b["x_t"][r:r + 1], b["instr"][r:r + 1], words[r, j][None]
        assert torch.allclose(goal[r, j], verifiers.subgoal_candidates(model, tok, x, instr, w, k=2)[0, 0], atol=1e-5)
        with torch.no_grad():
            logits, _ = model([x], evlp._task(1, "<plan>", "cpu"), instr, evlp.shift_right(w), want_image=False)
        naive = sum(torch.log_softmax(logits[0, i], -1)[t].item() for i, t in enumerate(w[0].tolist())
                    if t != evlp.VOCAB.pad)
        assert np.isclose(logp[r, j].item(), naive, atol=1e-4)
    frames, instr = evlp.to_u8(b["x_t"]), [evlp.VOCAB.decode(i) for i in b["instr"].tolist()]
    pol = evlp.Policy(cfg, "multimodal").eval()
    scorers = {"idm": lambda cand, words: verifiers.idm_scores(model, b["x_t"], cand, words),
               "consensus": lambda cand, words: verifiers.consensus_scores(b["x_t"], cand),
               "policy": lambda cand, words: verifiers.policy_scores(pol, b["x_t"], words)}   # the words alone
    for by, scorer in scorers.items():
        runs = [verifiers.VerifyingSystem("w", cfg, tok, model, pol, verify_words=4, verify_by=by).act(frames, instr)
                for _ in range(2)]
        assert runs[0][0] == runs[1][0] and np.array_equal(runs[0][1], runs[1][1]), by   # seeded: the same on a rerun
        with torch.random.fork_rng(devices=[]):   # the system's own seeded draw, scored here again
            torch.manual_seed(cfg.seed * 100003 + 1)
            words = verifiers.word_candidates(model, b["x_t"], b["instr"], 4)
            cand, _ = verifiers.imagined_subgoals(model, tok, b["x_t"], b["instr"], words)
        with torch.no_grad():
            best = scorer(cand, words).argmax(1)
        assert runs[0][0] == [evlp.VOCAB.decode(words[r, best[r]].tolist()) for r in range(5)], by
        assert np.array_equal(runs[0][1], evlp.to_u8(cand[torch.arange(5), best])), by
    for bad in (dict(verify=4), dict(retry=True), dict(text=False)):
        with pytest.raises(ValueError, match="verify"):
            verifiers.VerifyingSystem("w", cfg, tok, model, pol, verify_words=4, **bad)
    with pytest.raises(ValueError, match="learned multimodal policy"):
        verifiers.VerifyingSystem("w", cfg, tok, model, "oracle", verify_words=4, verify_by="policy")


def test_policy_scores_are_the_log_probability_of_the_policys_argmax_pick_and_place(parts, verifiers):
    """policy_scores (B, K): for each candidate's words, log-softmax of the policy's argmax pick plus that of its argmax
    place given that pick, with x_t as the goal (words alone) or each candidate's own goal image; a naive per-row loop
    over Policy.forward agrees, and a candidate's score does not depend on the others beside it."""
    cfg, D, tok, sem = parts
    torch.manual_seed(5)
    model, pol = evlp.EVLP(cfg, tok, sem).eval(), evlp.Policy(cfg, "multimodal").eval()
    b = evlp.batch_of(D, torch.arange(3))
    words = verifiers.word_candidates(model, b["x_t"], b["instr"], 4)                    # (3, 4, L)
    goal, _ = verifiers.imagined_subgoals(model, tok, b["x_t"], b["instr"], words)
    S = b["x_t"].shape[-1]
    for g in (None, goal):
        score = verifiers.policy_scores(pol, b["x_t"], words, g)
        assert score.shape == (3, 4) and (score <= 0).all()
        for r, j in ((0, 0), (2, 3), (1, 2)):
            x = b["x_t"][r:r + 1]
            gj = x if g is None else g[r, j][None]
            with torch.no_grad():
                lp = torch.log_softmax(pol(x, gj, words[r, j][None], torch.zeros(1, 1, S, S)), -1)[0]
                pick = evlp._pixel_to_xy(lp.argmax()[None], S)
                lq = torch.log_softmax(pol(x, gj, words[r, j][None], evlp.Policy.heatmap(pick, S)), -1)[0]
            assert np.isclose(score[r, j].item(), (lp.max() + lq.max()).item(), atol=1e-4)
    alone = verifiers.policy_scores(pol, b["x_t"][1:2], words[1:2, 2:3])
    assert np.isclose(alone.item(), verifiers.policy_scores(pol, b["x_t"], words)[1, 2].item(), atol=1e-4)


def test_swap_object_word_changes_one_word_of_the_name_and_finds_where_the_new_name_is(parts, verifiers):
    """swap_object_word changes exactly one of the object's three words, to another word of its kind, on the picking
    rows it draws; the target is the centre of the pickable object so named, NaN (absent) where none is; the policy's
    absent output adds one logit that act() never picks, and policy_loss with absent_share is the pick pass's
    cross-entropy on the swapped words (absent or the other object) plus the true place pass's (a hand-built loss)."""
    cfg, D, tok, sem = parts
    b = evlp.batch_of(D, torch.arange(len(D["x_t"])))
    torch.manual_seed(0)
    out, xy, rows = evlp.swap_object_word(b["act"], b["obj_name"], b["obj_xy"], 0.6)
    assert rows.any() and (~rows).any() and torch.equal(out[~rows], b["act"][~rows])
    changed = out[rows] != b["act"][rows]
    assert (changed.sum(1) == 1).all() and not changed[:, :2].any() and not changed[:, 5:].any()
    kinds = [set(evlp._COLOR_IDS.tolist()), set(evlp._LETTER_IDS.tolist()), {evlp.VOCAB.stoi[w] for w in envs.SIZES}]
    for old, new in zip(b["act"][rows][changed].tolist(), out[rows][changed].tolist()):
        assert any(old in k and new in k for k in kinds) and old != new
    for r in rows.nonzero()[:, 0].tolist():
        names = [evlp.VOCAB.decode(n.tolist()) for n in b["obj_name"][r]]
        name = evlp.VOCAB.decode(out[r, 2:5].tolist())
        if name in names:
            assert torch.equal(xy[r], b["obj_xy"][r, names.index(name)])
        else:
            assert xy[r].isnan().all()
    c = evlp.replace(cfg, policy_absent=0.5)
    pol = evlp.Policy(c, "multimodal")
    S = b["x_t"].shape[-1]
    zero = torch.zeros(len(b["x_t"]), 1, S, S)
    logits = pol(b["x_t"], b["x_next"], b["act"], zero)
    assert logits.shape == (len(b["x_t"]), S * S + 1)
    with torch.no_grad():
        pol.absent.bias.fill_(1e4)   # act() reads the table's pixels only, however sure the absent output is
        pick, _ = pol.act(b["x_t"][:2], b["x_next"][:2], b["act"][:2])
        pol.absent.bias.zero_()
    assert torch.equal(pick, evlp._pixel_to_xy(logits[:2, :S * S].argmax(-1), S))
    assert evlp.Policy(c, "instruction").absent is None and evlp.Policy(c, "image").absent is None
    torch.manual_seed(3)
    loss = evlp.policy_loss(pol, b, goal_dropout=0.0, absent_share=0.6)
    torch.manual_seed(3)
    out, xy, rows = evlp.swap_object_word(b["act"], b["obj_name"], b["obj_xy"], 0.6)
    target = torch.where(rows, torch.where(xy[:, 0].isnan(), S * S, evlp._xy_to_pixel(xy.nan_to_num(), S)),
                         evlp._xy_to_pixel(b["pick"], S))
    goal = torch.where(rows[:, None, None, None], b["x_t"], b["x_next"])
    lp = pol(b["x_t"], goal, out, zero)
    lq = pol(b["x_t"], b["x_next"], b["act"], evlp.Policy.heatmap(b["pick"], S))[:, :S * S]
    hand = torch.nn.functional.cross_entropy(lp, target) + torch.nn.functional.cross_entropy(lq, evlp._xy_to_pixel(b["place"], S))
    assert torch.isclose(loss, hand, atol=1e-5)
    score = verifiers.policy_scores(pol.eval(), b["x_t"][:3], b["act"][:3, None])   # log P(present)
    with torch.no_grad():
        p = torch.softmax(pol(b["x_t"][:3], b["x_t"][:3], b["act"][:3], zero[:3]), -1)
    assert torch.allclose(score[:, 0].exp(), 1 - p[:, -1], atol=1e-5)


def test_sft_idm_weight_adds_the_idm_loss_to_the_sft_and_rsft_steps(parts, monkeypatch):
    """With sft_idm_weight = w an SFT (RSFT) step's loss is the step's loss without it plus w * idm_loss on the same
    batch; pretraining is unchanged (it has the IDM term already)."""
    cfg, D, tok, sem = parts
    step_fns = {}

    def capture(module, steps, lr, desc, step_fn, *args, **kw):
        step_fns[desc] = step_fn
        return [0.0], []
    monkeypatch.setattr(evlp, "_loop", capture)
    for stage, seed in (("sft", 3), ("rsft", 4), ("pretrain", 2)):
        loss = {}
        for w in (0.0, 0.5):
            c = evlp.replace(cfg, sft_idm_weight=w)
            torch.manual_seed(0)
            model = evlp.EVLP(c, tok, sem)
            evlp.train_planner(c, model, D, stage, 1, evlp.make_reward_fn(tok, c))
            torch.manual_seed(1)   # the RSFT step's K samples: the same for both weights
            loss[w] = step_fns[stage](0).item()
        b = evlp.batch_of(D, evlp._sampler(len(D["x_t"]), cfg.batch, cfg.seed + seed)())
        with torch.no_grad():
            idm = evlp.idm_loss(model, b).item()
        expected = 0.0 if stage == "pretrain" else 0.5 * idm
        assert np.isclose(loss[0.5] - loss[0.0], expected, atol=1e-4), stage


def test_verify_executes_the_best_scored_of_k_one_pass_candidates_for_the_greedy_words(parts, verifiers):
    """idm_logprob is Eq. 1's log-likelihood (a naive per-word loop agrees); subgoal_candidates' first candidate is
    plan()'s argmax image; consensus_scores is each candidate's mean reward against the others (a naive loop);
    System(verify=K) keeps the greedy words, executes the best-scored candidate by each scorer, and draws the same
    samples on a rerun; verify refuses planners that cannot give K one-pass images, and unknown scorers."""
    cfg, D, tok, sem = parts
    torch.manual_seed(4)
    model = evlp.EVLP(cfg, tok, sem).eval()
    b = evlp.batch_of(D, torch.arange(5))
    act, ids = model.plan(b["x_t"], b["instr"], k=1, greedy=True, text=True)
    lp = evlp.idm_logprob(model, b["x_t"], b["x_next"], act)
    logits, _ = model([b["x_t"], b["x_next"]], evlp._task(5, "<idm>", "cpu"),
                      act_in=torch.cat([torch.full((5, 1), evlp.VOCAB.bos), act[:, :-1]], 1), want_image=False)
    naive = [sum(torch.log_softmax(logits[r, i], -1)[w].item() for i, w in enumerate(act[r].tolist())
                 if w != evlp.VOCAB.pad) for r in range(5)]
    assert np.allclose(lp.detach().numpy(), naive, atol=1e-4)
    cand = verifiers.subgoal_candidates(model, tok, b["x_t"], b["instr"], act, k=4)
    assert cand.shape == (5, 4, 3, 64, 64)
    assert torch.allclose(cand[:, 0], tok.decode(evlp.targets_to_ids(ids[:, 0], cfg)))
    assert not torch.equal(cand[:, 1], cand[:, 0])   # the samples differ from the argmax image
    with torch.no_grad():
        idm = verifiers.idm_scores(model, b["x_t"], cand, act)
        assert torch.allclose(idm[:, 2], evlp.idm_logprob(model, b["x_t"], cand[:, 2], act))
    mbr = verifiers.consensus_scores(b["x_t"], cand)
    x_t, gen = evlp.to_u8(b["x_t"]), [evlp.to_u8(cand[:, j]) for j in range(4)]
    assert np.isclose(mbr[3, 1].item(), np.mean([evlp.dynamic_reward(x_t[3], gen[1][3], gen[m][3]) for m in (0, 2, 3)]))
    frames, instr = evlp.to_u8(b["x_t"]), [evlp.VOCAB.decode(i) for i in b["instr"].tolist()]
    pol = evlp.Policy(cfg, "multimodal").eval()
    greedy = evlp.System("g", cfg, tok, model, pol).act(frames, instr)
    scorers = {"idm": lambda cand: verifiers.idm_scores(model, b["x_t"], cand, act),
               "consensus": lambda cand: verifiers.consensus_scores(b["x_t"], cand),
               "policy": lambda cand: verifiers.policy_scores(pol, b["x_t"], act[:, None].expand(-1, 4, -1), cand)}
    for by, scorer in scorers.items():
        runs = [verifiers.VerifyingSystem("v", cfg, tok, model, pol, verify=4, verify_by=by).act(frames, instr)
                for _ in range(2)]
        assert runs[0][0] == greedy[0] and np.array_equal(runs[0][1], runs[1][1]) and np.array_equal(runs[0][2], runs[1][2])
        with torch.random.fork_rng(devices=[]):   # the system's own seeded draw, scored here again
            torch.manual_seed(cfg.seed * 100003 + 1)
            cand = verifiers.subgoal_candidates(model, tok, b["x_t"], b["instr"], act, k=4)
        with torch.no_grad():
            best = scorer(cand).argmax(1)
        assert np.array_equal(runs[0][1], evlp.to_u8(cand[torch.arange(5), best])), by
    with pytest.raises(ValueError, match="one-pass planner"):
        verifiers.VerifyingSystem("v", cfg, tok, evlp.EVLP(evlp.replace(cfg, ar=True), tok, sem), pol, verify=4)
    with pytest.raises(ValueError, match="one-pass planner"):
        verifiers.VerifyingSystem("v", cfg, tok, evlp.EVLP(evlp.replace(cfg, maskgit_steps=4), tok, sem), pol, verify=4)
    with pytest.raises(ValueError, match="one-pass planner"):
        verifiers.VerifyingSystem("v", cfg, tok, model, pol, text=False, verify=4)
    with pytest.raises(ValueError, match="verify_by"):
        verifiers.VerifyingSystem("v", cfg, tok, model, pol, verify=4, verify_by="vibes")


def test_dagger_record_relabels_reached_states_with_the_oracle_step_and_its_frame():
    """The first state a system reaches is the reset scene, so its relabelled row is the demo's first transition
    for that seed: same frame, the oracle's words and pick/place, and the frame that step gives."""
    rows = {k: [] for k in envs.collect([], 0)}
    res = evlp.evaluate(_RandomTextSystem("garbage", tiny_cfg(), actor="oracle"), tasks=["stack-all"], episodes=1,
                        seed=0, progress=False, record=rows)
    demo = envs.collect("stack-all", 1, seed=0)
    assert res["per_task"]["stack-all"]["sr"] == 0.0 and len(rows["x_t"]) >= 2
    for k in ("x_t", "x_next", "pick", "place"):
        np.testing.assert_array_equal(np.asarray(rows[k][0], demo[k].dtype), demo[k][0])
    assert rows["action"][0] == demo["action"][0] and rows["instruction"][0] == demo["instruction"][0]


def test_oracle_words_executed_by_ground_solve_tasks():
    """Planner + oracle actor path: the oracle's own words, grounded by env.ground, solve the task."""
    for task in ("stack-all", "transportation"):
        env = envs.make(task)
        env.reset(seed=10001)
        while not env.unwrapped.is_success() and env.unwrapped.steps < env.unwrapped.max_steps:
            g = env.unwrapped.ground(env.unwrapped.oracle_step()[0])
            env.step(np.array([*g[0], *g[1]], np.float32))
        assert env.unwrapped.is_success(), task


def test_quick_pipeline_runs_every_stage_and_resumes(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = evlp.replace(tiny_cfg(), name="t", eval_episodes=1, episodes=3, dagger_rounds=1, dagger_episodes=1, dagger_steps=2)
    m, _ = evlp.pipeline(cfg, progress=False)
    stages = set(m["stages"])
    assert {"tokenizer", "semantic", "planner_pretrain", "planner_sft", "planner_rsft", "policy_multimodal",
            "planner_dagger0", "policy_dagger0"} <= stages
    train_rows = len(envs.split_by_episode(envs.load_npz("runs/t/demos.npz"))[0]["x_t"])
    relabelled = len(envs.load_npz("runs/t/dagger0.npz")["x_t"])
    assert relabelled >= len(envs.TASKS) and m["stages"]["planner_dagger0"]["rows"] == train_rows + relabelled
    assert set(m["eval"]["sr_family"]) == set(envs.FAMILIES) and 0 <= m["eval"]["sr_mean"] <= 1
    held_tasks = len(set(envs.split_by_episode(envs.load_npz("runs/t/demos.npz"))[1]["task"]))
    assert m["stages"]["planner_sft"]["heldout_tasks"] == m["stages"]["policy_multimodal"]["heldout_tasks"] == held_tasks
    assert 0 <= m["stages"]["semantic"]["retrieval_top1_same_task"] <= 1 and m["stages"]["semantic"]["heldout_tasks"] == held_tasks
    ck = torch.load("runs/t/planner_sft.pt", weights_only=True)   # metrics from before the fix: measured again
    del ck["metrics"]["heldout_tasks"], ck["metrics"]["plan_exact_family"]
    torch.save(ck, "runs/t/planner_sft.pt")
    t0 = time.perf_counter()
    m2, _ = evlp.pipeline(cfg, progress=False)
    assert time.perf_counter() - t0 < m["seconds"]["total"] and m2["eval"] == m["eval"]
    assert m2["stages"]["planner_sft"]["plan_exact_family"] == m["stages"]["planner_sft"]["plan_exact_family"]
    m3, _ = evlp.pipeline(evlp.replace(cfg, dagger_rounds=2), progress=False)   # one more round: evaluated again
    assert m3["eval"]["after"][-2:] == ["planner_dagger1", "policy_dagger1"] and "1" in m3["dagger_rollouts"]
    before = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs" / "t").iterdir()}
    with pytest.raises(ValueError, match="sem_warmup"):   # stages trained otherwise must not load as if they matched
        evlp.pipeline(evlp.replace(cfg, dagger_rounds=2, sem_warmup=0.5), progress=False)
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs" / "t").iterdir()} == before   # nothing touched
    # --policy_goal generated from the same planner (copied stages): only the policy stage trains, on generated goals
    os.makedirs("runs/g")
    for f in ("demos.npz", "tokenizer.pt", "semantic.pt", "planner_pretrain.pt", "planner_sft.pt", "planner_rsft.pt"):
        shutil.copy(f"runs/t/{f}", f"runs/g/{f}")
    gen, _ = evlp.pipeline(evlp.replace(cfg, name="g", dagger_rounds=0, policy_goal="generated"), progress=False,
                           until="policy")
    assert set(gen["seconds"]) == {"tokenize", "subgoals", "policy_multimodal"}
    own = torch.load("runs/t/policy_multimodal.pt", weights_only=True)["state"]["policy"]
    other = torch.load("runs/g/policy_multimodal.pt", weights_only=True)["state"]["policy"]
    assert not torch.equal(own["out.weight"], other["out.weight"])   # the same init and batches, other goals


def test_heldout_metrics_spread_over_every_task_not_the_first_rows():
    V = {"x_t": torch.zeros(200, 1), "task": np.repeat(list(envs.TASKS), 10)}   # task order, as envs.collect gives
    b = evlp.heldout_batch(V, 40)
    assert len(b["task"]) == 40 and set(b["task"]) == set(envs.TASKS)
    assert len(evlp.heldout_batch(V, 500)["task"]) == 200
    fam = evlp.per_family([1.0] * 100 + [0.0] * 100, V["task"])
    assert fam["stacking"] == 1.0 and fam["spell"] == 0.0


def test_pipeline_until_stops_after_the_named_stage_and_later_calls_resume(tmp_path, monkeypatch):
    """The notebooks train the pipeline piece by piece: until='semantic' trains no planner, and a later
    call with until='planner_pretrain' loads the tokenizer and semantic encoder instead of retraining them."""
    monkeypatch.chdir(tmp_path)
    cfg = evlp.replace(tiny_cfg(), name="u", eval_episodes=1, episodes=2)
    m, (tok, sem, model, pol) = evlp.pipeline(cfg, progress=False, until="semantic")
    assert tok is not None and sem is not None and model is None and pol is None
    assert set(m["stages"]) == {"tokenizer", "semantic"} and not (tmp_path / "runs" / "u" / "planner_pretrain.pt").exists()
    before = dict(m["seconds"])
    m, (_, _, model, pol) = evlp.pipeline(cfg, progress=False, until="planner_pretrain")
    assert model is not None and pol is None and "planner_sft" not in m["stages"]
    assert m["seconds"]["tokenizer"] == before["tokenizer"]   # loaded, not retrained (timers keep the training run)
    with pytest.raises(ValueError, match="entropy_temp"):   # the unfinished run resumed with another tokenizer config
        evlp.pipeline(evlp.replace(cfg, entropy_temp=0.1), progress=False, until="semantic")


def test_a_stage_is_refused_when_a_field_its_training_reads_differs_and_kept_when_only_later_ones_do(tmp_path, parts):
    cfg, D, tok, sem = parts
    path = str(tmp_path / "policy.pt")
    pol = evlp.Policy(cfg, "multimodal")
    evlp.save_ckpt(path, {"policy": pol}, cfg, {})
    for later in (dict(rl=False), dict(plan_text=False), dict(sft_steps=7), dict(eval_episodes=3)):   # tables share it
        evlp.load_ckpt(path, {"policy": pol}, evlp.replace(cfg, **later), "policy", "policy_multimodal")
    with pytest.raises(ValueError, match="policy_steps"):
        evlp.load_ckpt(path, {"policy": pol}, evlp.replace(cfg, policy_steps=7), "policy", "policy_multimodal")
    evlp.save_ckpt(path, {"tokenizer": tok}, cfg, {})
    evlp.load_ckpt(path, {"tokenizer": tok}, evlp.replace(cfg, lr=5e-4), "tokenizer", "tokenizer")
    assert "lr" in evlp.train_fields("planner_pretrain") and "rl" not in evlp.train_fields("planner_sft")
    assert "rl" in evlp.train_fields("planner_rsft") and "dagger_steps" in evlp.train_fields("policy_dagger1")
    assert set(evlp.train_fields("planner_dagger0")) >= set(evlp.train_fields("planner_sft_more"))


def test_a_resumed_run_trains_what_an_uninterrupted_one_does(tmp_path, monkeypatch):
    """Each stage reseeds when it ends, so later stages draw the same numbers whether it trained or was loaded:
    a run resumed after its encoders (or started from another run's, as the tables do) is the same run."""
    monkeypatch.chdir(tmp_path)
    cfg = evlp.replace(tiny_cfg(), name="whole", episodes=2)
    evlp.pipeline(cfg, progress=False, until="policy")
    os.makedirs("runs/resumed")
    for f in ("demos.npz", "tokenizer.pt", "semantic.pt"):
        shutil.copy(f"runs/whole/{f}", f"runs/resumed/{f}")
    evlp.pipeline(evlp.replace(cfg, name="resumed"), progress=False, until="policy")
    for f in ("planner_pretrain.pt", "planner_rsft.pt", "policy_multimodal.pt"):
        a, b = (torch.load(f"runs/{r}/{f}", weights_only=True)["state"] for r in ("whole", "resumed"))
        assert all(torch.equal(a[m][k], b[m][k]) for m in a for k in a[m]), f


def test_last_lr_sets_the_peak_of_the_last_planner_stage_only(monkeypatch):
    seen = []
    monkeypatch.setattr(evlp, "_loop", lambda module, steps, lr, *a, **k: seen.append(lr) or ([0.0], []))
    cfg = evlp.replace(tiny_cfg(), lr=1e-3, last_lr=1e-4)
    D = {"x_t": torch.zeros(4, 3, 8, 8)}
    for stage in ("sft", "rsft", "sft_more"):
        evlp.train_planner(cfg, None, D, stage, 1)
    assert seen == [1e-3, 1e-4, 1e-4]


def test_table1_writes_the_issue_format_and_resumes(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = evlp.replace(tiny_cfg(), eval_episodes=1, episodes=3)
    toy = {s: {k: v for k, v in o.items() if k not in tables.BATCH24} for s, o in tables.TABLES["table1"].items()}
    monkeypatch.setitem(tables.TABLES, "table1", toy)   # the systems without their BATCH24 schedule: toy budgets
    out = str(tmp_path / "t1.json")
    res = tables.run_table("table1", cfg, seeds=(0,), systems=("end_to_end", "evlp_rsft"), out_path=out)
    assert set(res["systems"]) == {"end_to_end", "evlp_rsft"} and res["seeds"] == [0]
    for fam in (*envs.FAMILIES, "mean"):
        assert 0 <= res["systems"]["evlp_rsft"][fam]["mean"] <= 1 and res["systems"]["evlp_rsft"][fam]["std"] == 0
    assert "oracle_actor" in res["runs"]["evlp_rsft/seed0"] and "oracle_actor" not in res["runs"]["end_to_end/seed0"]
    assert res["runs"]["evlp_rsft/seed0"]["machine"] == evlp.machine()   # timings differ ~3x between CPUs
    assert not os.path.exists(tmp_path / "runs" / "table1_s0_end_to_end" / "planner_sft.pt")   # no planner trained
    t0 = time.perf_counter()
    again = tables.run_table("table1", cfg, seeds=(0,), systems=("end_to_end", "evlp_rsft"), out_path=out)
    assert time.perf_counter() - t0 < 1.0 and again["runs"] == res["runs"]


@pytest.fixture(scope="module")
def finished_src(tmp_path_factory):
    """A finished tiny run `runs/src`, the SFT checkpoint fig6 and compressibility train from."""
    cfg = evlp.replace(tiny_cfg(), name="src", eval_episodes=1, episodes=2)
    root = tmp_path_factory.mktemp("src")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(root)
        evlp.pipeline(cfg, progress=False)
    return cfg, root / "runs" / "src"


def _start_from(finished_src, tmp_path, monkeypatch):
    cfg, src = finished_src
    shutil.copytree(src, tmp_path / "runs" / "src")
    monkeypatch.chdir(tmp_path)
    return cfg


def test_fig6_trains_rsft_and_sft_only_from_one_sft_checkpoint_reuses_an_identical_run_and_resumes(finished_src, tmp_path, monkeypatch):
    cfg = _start_from(finished_src, tmp_path, monkeypatch)
    out = str(tmp_path / "fig6.json")
    res = tables.fig6(evlp.replace(cfg, name="default"), seeds=(0,), out_path=out)   # finds runs/src by its config
    rsft, sft, dec = res["runs"]["rsft/seed0"], res["runs"]["sft/seed0"], res["runs"]["rsft_decoded/seed0"]
    assert rsft["from"] == sft["from"] == dec["from"] == "src" and not sft["train_reward"]
    assert len(rsft["train_reward"]) == len(dec["train_reward"]) == cfg.rsft_steps
    assert json.load(open("runs/fig6_s0_rsft_decoded/metrics.json"))["config"]["reward"] == "dynamic_decoded"
    assert {"dynamic", "dynamic_decoded", "jpeg_kb"} <= set(dec["heldout_curve"][0][1])
    assert [s for s, _ in rsft["heldout_curve"]] == [s for s, _ in sft["heldout_curve"]] and rsft["heldout_curve"][0][0] == 0
    same = lambda a, b: open(a, "rb").read() == open(b, "rb").read()
    assert same("runs/src/planner_sft.pt", "runs/fig6_s0_rsft/planner_sft.pt") and os.path.exists(out.replace(".json", ".png"))
    assert os.path.exists("runs/fig6_s0_sft/planner_sft_more.pt") and not os.path.exists("runs/fig6_s0_sft/planner_rsft.pt")
    rsft_seconds = lambda run: json.load(open(f"runs/{run}/metrics.json"))["seconds"]["planner_rsft"]
    assert rsft_seconds("fig6_s0_rsft") == rsft_seconds("src")   # src has fig6's rsft config: reused, not trained again
    assert res["command"] == f"python evlp.py fig6 --out {out}"
    monkeypatch.setattr(tables, "pipeline", lambda *a, **k: pytest.fail("a finished fig6 run was trained again"))
    assert tables.fig6(evlp.replace(cfg, name="default"), seeds=(0,), out_path=out)["runs"] == json.loads(json.dumps(res["runs"]))
    with pytest.raises(SystemExit, match="seed 1"):
        tables.fig6(evlp.replace(cfg, name="default"), seeds=(1,), out_path=out)


def test_compressibility_trains_both_jpeg_rewards_from_the_sft_checkpoint_reuses_the_control_and_resumes(finished_src, tmp_path, monkeypatch):
    cfg = _start_from(finished_src, tmp_path, monkeypatch)
    out = str(tmp_path / "compressibility.json")
    res = tables.compressibility(evlp.replace(cfg, name="default"), seeds=(0,), out_path=out)
    assert set(res["runs"]) == {"dynamic/seed0", "compress/seed0", "incompress/seed0"}
    assert all(v["from"] == "src" and len(v["train_reward"]) == cfg.rsft_steps for v in res["runs"].values())
    assert json.load(open("runs/compressibility_s0_compress/metrics.json"))["config"]["reward"] == "compress"
    same = lambda a, b: open(a, "rb").read() == open(b, "rb").read()
    assert same("runs/src/planner_sft.pt", "runs/compressibility_s0_incompress/planner_sft.pt")
    assert not same("runs/src/planner_rsft.pt", "runs/compressibility_s0_compress/planner_rsft.pt")
    rsft_seconds = lambda run: json.load(open(f"runs/{run}/metrics.json"))["seconds"]["planner_rsft"]
    assert rsft_seconds("compressibility_s0_dynamic") == rsft_seconds("src")   # the control is src, not trained again
    assert res["command"] == f"python evlp.py compressibility --out {out}"
    monkeypatch.setattr(tables, "pipeline", lambda *a, **k: pytest.fail("a finished compressibility run was trained again"))
    again = tables.compressibility(evlp.replace(cfg, name="default"), seeds=(0,), out_path=out)
    assert again["runs"] == json.loads(json.dumps(res["runs"]))
    with pytest.raises(SystemExit, match="compressibility: no finished run with the config of seed 1"):
        tables.compressibility(evlp.replace(cfg, name="default"), seeds=(1,), out_path=out)


def test_the_default_is_batch12s_schedule_with_more_sft_and_the_tables_trained_before_keep_theirs():
    default = evlp.asdict(evlp.Config())
    assert all(default[k] == v for k, v in {**tables.BATCH12, "sft_steps": 5200}.items()) and default["tok_batch"] == 16
    del default["tok_batch"]   # a metrics.json written before session 53 has no tok_batch: its tokenizer trained on 64
    assert evlp.config_from_dict(default).tok_batch == 64
    for table, systems in tables.TABLES.items():   # all but AT_TODAY trained before session 55: their stored runs must
        if table not in tables.AT_TODAY:           # still match
            assert all(evlp.replace(evlp.Config(), **o).tok_batch == 64 for o in systems.values()), table
            continue
        for system, o in systems.items():   # today's default but for the fields that make each system
            diff = evlp.config_diff(evlp.asdict(evlp.replace(evlp.Config(), **o)), evlp.Config())
            assert set(diff) <= {"rl", "ar", "plan_text", "generate", "policy", "use_spatial", "use_semantic", "idm", "fdm",
                                 "sft"}, (table, system, diff)
    for table in ("table1", "ablations", "dagger", "budget", "vision"):   # their stored runs must still match by config
        for system, o in tables.TABLES[table].items():
            cfg = evlp.asdict(evlp.replace(evlp.Config(), **o))
            assert system in ("batch12", "batch8", "long_pre3_b12", "batch12_hn", "batch12_sft", "batch12_hn_sft") or \
                cfg["batch"] == 24, (table, system)
    for table in ("table1_b12", "ablations_b12"):
        assert all(evlp.replace(evlp.Config(), **o).batch == 12 for o in tables.TABLES[table].values())


def test_configs_saved_before_the_semantic_warmup_moved_read_as_what_they_trained_and_the_tables_keep_it():
    old = evlp.asdict(evlp.Config())
    del old["sem_lr"], old["sem_warmup"]   # a metrics.json written before session 23 has neither field
    assert evlp.config_from_dict(old).sem_lr == 2e-3 and evlp.config_from_dict(old).sem_warmup == 0.03
    assert evlp.Config().sem_warmup == 0.1 and evlp.config_from_dict(evlp.asdict(evlp.Config())).sem_warmup == 0.1
    for table, systems in tables.TABLES.items():
        for system, o in systems.items():
            cfg = evlp.replace(evlp.Config(), **o)
            if table in tables.AT_LR1E3 + tables.AT_TODAY:   # trained at session 27-54's default or today's (tables 1
                assert cfg.sem_warmup == 0.1 and cfg.lr == 1e-3, (table, system)   # and 3: their reference IS it)
                ref = evlp.replace(evlp.Config(), **next(iter(systems.values())))
                today = {} if table in tables.AT_TODAY else tables.DEFAULT_27_54
                assert table == "language_policy" or ref == evlp.replace(evlp.Config(), **today)
            else:
                assert cfg.sem_warmup == 0.03, (table, system)


def test_amp_is_on_by_default_only_with_bfloat16_units_and_tables_and_old_configs_stay_float32(monkeypatch):
    """Config.amp defaults to native_bf16() (AVX512-BF16 / AMX); a config saved before the field existed trained in
    float32; the table commands, Fig. 6 and App. B.1 train in float32 unless --amp is given (their runs did)."""
    for native in (True, False):
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: native)
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
        assert evlp.Config().amp is native and evlp.config_from_dict(evlp.asdict(evlp.Config())).amp is native
        old = evlp.asdict(evlp.Config())
        del old["amp"]   # a metrics.json written before session 47
        assert evlp.config_from_dict(old).amp is False
        seen = []
        monkeypatch.setattr(tables, "run_table", lambda table, base, **kw: seen.append(base.amp))
        monkeypatch.setattr(tables, "fig6", lambda base, **kw: seen.append(base.amp))
        evlp.main(["table1_tokb16", "--seeds", "0"])
        evlp.main(["fig6", "--seeds", "0"])
        evlp.main(["table1_tokb16", "--seeds", "0", "--amp", "true"])
        assert seen == [False, False, True]


def test_tables_share_a_stage_only_when_it_would_train_identically():
    base = evlp.Config()
    ref = lambda table: evlp.replace(base, **next(iter(tables.TABLES[table].values())))   # the table's reference system
    share = lambda table, system: tables.shared_stages(table, system, evlp.replace(base, **tables.TABLES[table][system]), ref(table), "ref")
    assert ("ref", "policy_multimodal.pt") in share("table1", "evlp_sft")
    assert ("ref", "planner_sft.pt") in share("table1", "evlp_sft")
    long_rsft = share("budget", "long_rsft")   # trains its policy 3x longer: it must not load the reference's
    assert ("ref", "policy_multimodal.pt") not in long_rsft and ("ref", "planner_pretrain.pt") in long_rsft
    long_sft = share("budget", "long_sft")     # the no-RL control takes its SFT stage and policy from long_rsft
    assert ("budget_s0_long_rsft", "planner_sft.pt") in long_sft and ("budget_s0_long_rsft", "policy_multimodal.pt") in long_sft
    assert ("ref", "policy_multimodal.pt") not in long_sft
    long_qxt = share("budget", "long_qxt")     # copy-prior queries: its own planner stages, long_rsft's policy
    assert ("budget_s0_long_rsft", "policy_multimodal.pt") in long_qxt and not any("planner" in f for _, f in long_qxt)
    long_pre3 = share("budget", "long_pre3")   # "vision:pretrain_x3/...": another table's run at the same seed
    assert ("vision_s0_pretrain_x3", "planner_pretrain.pt") in long_pre3 and ("ref", "planner_pretrain.pt") not in long_pre3
    pre3_hn = share("budget", "long_pre3_hn")  # another encoder: vision's hard-negative one, and its own pretraining on it
    assert ("vision_s0_sem_hardneg_x2", "semantic.pt") in pre3_hn and ("ref", "semantic.pt") not in pre3_hn
    assert ("budget_s0_long_pre3", "policy_multimodal.pt") in pre3_hn and not any("planner" in f for _, f in pre3_hn)
    hn_sft = share("budget", "batch12_hn_sft")   # the SFT-only control of batch12_hn: its encoder, pretraining and SFT
    assert ("vision_s0_sem_hardneg_x2", "semantic.pt") in hn_sft and ("budget_s0_batch12_hn", "planner_sft.pt") in hn_sft
    assert ("ref", "semantic.pt") not in hn_sft and ("ref", "policy_multimodal.pt") not in hn_sft
    assert ("ref", "semantic.pt") in share("vision", "adapter_k3")
    own_sem = tables.shared_stages("vision", "adapter_k3", evlp.replace(ref("vision"), sem_steps=10), ref("vision"), "ref")
    assert ("ref", "semantic.pt") not in own_sem and ("ref", "policy_multimodal.pt") in own_sem
    hardneg = share("vision", "sem_hardneg")    # another semantic encoder: it trains its own, and every planner stage
    assert ("ref", "semantic.pt") not in hardneg and ("ref", "policy_multimodal.pt") in hardneg
    assert not any("planner" in f for _, f in hardneg)
    wide = share("vision", "wide")              # another width: the encoders and the policy, no planner stage
    assert ("ref", "tokenizer.pt") in wide and ("ref", "policy_multimodal.pt") in wide and not any("planner" in f for _, f in wide)
    g, b = share("ablations_b12", "G_rl_only"), share("ablations_b12", "B_wo_en")   # table 3 on batch12's schedule
    assert ("ref", "planner_pretrain.pt") in g and ("ref", "planner_sft.pt") not in g
    assert ("ref", "policy_multimodal.pt") in b and not any("planner" in f for _, f in b)
    x3 = share("language_policy", "language_policy_x3")   # the language planner's own planner stages, a 3x longer policy
    assert {("ref", f"planner_{s}.pt") for s in ("pretrain", "sft", "sft_more")} <= set(x3)
    assert not any(f.startswith("policy") for _, f in x3)
    evlp_x3 = share("language_policy", "evlp_policy_x3")   # EVLP RSFT's planner from table 1's run at that seed
    assert ("table1_lr1e3_s0_evlp_rsft", "planner_rsft.pt") in evlp_x3 and not any(f.startswith("policy") for _, f in evlp_x3)
    visual_x3 = share("language_policy", "visual_policy_x3")   # ... and the visual planner's, subgoal images only
    assert ("table1_lr1e3_s0_visual_planner", "planner_rsft.pt") in visual_x3 and not any(f.startswith("policy") for _, f in visual_x3)
    assert not any(f.startswith(("planner", "policy")) for _, f in share("language_policy", "end_to_end_x3"))   # no planner


def test_torchrun_two_cpu_ranks_train_every_stage_with_identical_weights(tmp_path):
    """torchrun + DDP (gloo): each rank draws its own batches (seed + 1000 * rank), so the ranks' weights
    stay bit-identical only if the gradients really are averaged; the pipeline records every rank's digest."""
    tiny = ["--d_model", "32", "--n_layer", "2", "--n_head", "2", "--tok_width", "16", "--sem_dim", "8",
            "--policy_width", "8", "--batch", "4", "--episodes", "2", "--eval_episodes", "1"]
    steps = ["--tok_steps", "3", "--sem_steps", "3", "--pretrain_steps", "3", "--sft_steps", "3", "--rsft_steps", "2",
             "--policy_steps", "3"]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           os.path.join(os.path.dirname(os.path.abspath(__file__)), "evlp.py"), "--quick", "--name", "ddp", *tiny, *steps]
    out = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    m = json.load(open(tmp_path / "runs" / "ddp" / "metrics.json"))
    assert m["ddp"]["world_size"] == 2
    digests = m["ddp"]["digests"]
    assert {"tokenizer", "semantic", "planner_pretrain", "planner_sft", "planner_rsft", "policy_multimodal"} <= set(digests)
    for stage, d in digests.items():
        assert len(d) == 2 and d[0] == d[1], stage
    assert 0 <= m["eval"]["sr_mean"] <= 1


def test_readme_and_results_tables_are_what_report_py_makes_from_results_files():
    """Every generated number in README.md / RESULTS.md comes from results/*.json: the blocks between the markers
    equal `python report.py`'s output now (a results file changed without `python report.py --write` fails here)."""
    import report
    for path, text in zip(("README.md", "RESULTS.md"), report.report()):
        doc = open(path).read()
        assert report.BEGIN in doc and report.END in doc, path
        block = doc.split(report.BEGIN, 1)[1].split(report.END, 1)[0]
        assert block == "\n" + text + "\n", f"{path}: run `python report.py --write`"


# ============================================================================= notebooks
@pytest.fixture(scope="module")
def fresh_notebook_run():
    """The notebooks share runs/nb_quick (each loads what an earlier one trained); start it from scratch."""
    shutil.rmtree("runs/nb_quick", ignore_errors=True)


@pytest.mark.parametrize("path", sorted(__import__("glob").glob("notebooks/*.ipynb")))
def test_notebook_runs_in_quick_mode(path, monkeypatch, fresh_notebook_run):
    import nbformat
    from nbclient import NotebookClient
    monkeypatch.setenv("EVLP_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": "notebooks"}}).execute()
    assert any(o.get("output_type") in ("stream", "display_data") for c in nb.cells for o in c.get("outputs", []))


def test_oracle_gives_up_cleanly_when_a_distractor_was_moved():
    env = envs.make("move-color-to-zone")
    env.reset(seed=10001)
    u = env.unwrapped
    while (s := u.oracle_step()) is not None:
        u.move(s[1], s[2])
    d = next(j for j, o in enumerate(u.objects) if o.movable and j not in u.goal.named)
    u.move((u.objects[d].x, u.objects[d].y), (0.5, 0.5))
    assert not u.is_success() and u.oracle_step() is None and isinstance(u.valid_actions(), list)
