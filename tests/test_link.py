"""Link budget (eq. (47), Table V) and the chain's per-hop ITM losses (envs/radio/link.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from envs.core.chain import directed_hops
from envs.radio.itm import itm_p2p
from envs.mission.world import World, build_link_model
from envs.radio.link import (
    FLAG_FREE_SPACE,
    FLAG_FREE_SPACE_FLOOR,
    FLAG_RX_HEIGHT_CLIPPED,
    FLAG_TX_HEIGHT_CLIPPED,
    ITM_WARNING_MASK,
    MODE_FREE_SPACE,
    LinkError,
    LinkModel,
    LinkReport,
    free_space_loss_db,
    hop_budgets_from_radios,
    johnson_noise_dbm,
    max_path_loss_db,
    required_snr_db,
)
from envs.scenario.model import load_scenario
from envs.radio.spec import NodeRadio
from envs.terrain.grid import Terrain

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.yaml"

STATION = NodeRadio(tx_power_dbm=37.0, gain_tx_dbi=6.0, gain_rx_dbi=6.0, noise_figure_db=8.0)
UAV = NodeRadio(tx_power_dbm=27.0, gain_tx_dbi=3.0, gain_rx_dbi=3.0, noise_figure_db=8.0)


# --------------------------------------------------------------------------------------------
# eq. (47), Table V
# --------------------------------------------------------------------------------------------


def test_johnson_noise_ktb():
    assert johnson_noise_dbm(1.0) == pytest.approx(-173.975, abs=1e-3)  # kT at 290 K, dBm/Hz
    assert johnson_noise_dbm(20e6) == pytest.approx(-100.965, abs=1e-3)
    assert round(johnson_noise_dbm(20e6)) == -101  # Table V's N^J
    assert johnson_noise_dbm(200e6) - johnson_noise_dbm(20e6) == pytest.approx(10.0)
    assert johnson_noise_dbm(20e6, 580.0) - johnson_noise_dbm(20e6) == pytest.approx(10 * math.log10(2))
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            johnson_noise_dbm(bad)
    with pytest.raises(ValueError):
        johnson_noise_dbm(20e6, 0.0)


def test_table_v_budgets_exact_with_table_noise():
    """Table V with N^J = -101 dBm, SNR 25 dB: the six kinds of hop."""
    n, snr = -101.0, 25.0
    assert max_path_loss_db(STATION, UAV, n, snr) == 114.0  # base -> UAV
    assert max_path_loss_db(UAV, STATION, n, snr) == 104.0  # UAV -> base, UAV -> target
    assert max_path_loss_db(UAV, UAV, n, snr) == 101.0  # UAV -> UAV
    assert max_path_loss_db(STATION, STATION, n, snr) == 117.0  # base -> target (direct)


def test_hop_budgets_of_paper_scenario():
    sc = load_scenario(PAPER, check_terrain=False)
    b = hop_budgets_from_radios(sc.radio, sc.radios)
    assert directed_hops(2) == [(0, 1), (1, 0), (1, 2), (2, 1), (2, 3), (3, 2)]
    # kTB gives -100.97 dBm, 0.035 dB under Table V's rounded -101: budgets 0.035 dB below.
    np.testing.assert_allclose(b, [114, 104, 101, 101, 104, 114], atol=0.05)
    np.testing.assert_array_equal(np.round(b), [114, 104, 101, 101, 104, 114])
    assert required_snr_db(sc.radio) == 25.0
    np.testing.assert_allclose(hop_budgets_from_radios(sc.radio, sc.radios), b)


def test_snr_models():
    sc = load_scenario(PAPER, check_terrain=False)
    r = sc.radio
    assert required_snr_db(r.model_copy(update={"fade_margin_db": 6.0})) == 31.0
    shannon = r.model_copy(update={"snr_model": "shannon"})
    expect = 10 * math.log10(2 ** (8 / 20) - 1)
    assert expect == pytest.approx(-4.956, abs=1e-3)
    assert required_snr_db(shannon) == pytest.approx(expect)
    assert required_snr_db(shannon.model_copy(update={"fade_margin_db": 10.0})) == pytest.approx(expect + 10)
    # 1 bit/s/Hz needs SNR 1 (0 dB); 2 bit/s/Hz needs 3 (4.77 dB).
    one = shannon.model_copy(update={"capacity_mbps": 20.0})
    assert required_snr_db(one) == pytest.approx(0.0, abs=1e-12)
    two = shannon.model_copy(update={"capacity_mbps": 40.0})
    assert required_snr_db(two) == pytest.approx(10 * math.log10(3))
    # The budget moves one for one with the SNR.
    b_table = hop_budgets_from_radios(r, sc.radios)
    b_shannon = hop_budgets_from_radios(shannon, sc.radios)
    np.testing.assert_allclose(b_shannon - b_table, 25.0 - expect)


def test_free_space_loss():
    assert free_space_loss_db(1000.0, 915.0) == pytest.approx(32.45 + 20 * math.log10(915))
    assert free_space_loss_db(0.0, 915.0) == pytest.approx(free_space_loss_db(1.0, 915.0))
    assert float(free_space_loss_db(1.0, 915.0)) == pytest.approx(31.68, abs=0.01)


# --------------------------------------------------------------------------------------------
# LinkModel on a synthetic terrain
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ridge_terrain() -> Terrain:
    """6 km x 6 km, 30 m grid: a 300 m ridge along x = 3 km on a gently sloping, hilly plain with
    some 5 m roughness (ITM's asymmetry between directions shows on irregular terrain)."""
    x = np.arange(201) * 30.0
    xx, yy = np.meshgrid(x, x)
    rough = np.random.default_rng(5).normal(0.0, 5.0, xx.shape)
    z = (
        100.0
        + 300.0 * np.exp(-(((xx - 3000.0) / 300.0) ** 2))
        + 0.01 * yy
        + 40.0 * np.sin(xx / 170.0) * np.cos(yy / 230.0)
        + rough
    )
    return Terrain.from_array(z, 30.0)


@pytest.fixture(scope="module")
def radio_spec():
    return load_scenario(PAPER, check_terrain=False).radio


@pytest.fixture(scope="module")
def model(ridge_terrain, radio_spec) -> LinkModel:
    return LinkModel(ridge_terrain, radio_spec, [STATION, UAV, UAV, STATION])


def _nodes(terrain: Terrain, rng: np.random.Generator, t: int) -> np.ndarray:
    """(t, 4, 3): stations 10 m above ground at fixed points, UAVs at random above 50 m AGL."""
    out = np.empty((t, 4, 3))
    st_xy = np.array([[500.0, 500.0], [5500.0, 5200.0]])
    g = terrain.height(st_xy[:, 0], st_xy[:, 1])
    out[:, 0] = (*st_xy[0], g[0] + 10.0)
    out[:, 3] = (*st_xy[1], g[1] + 10.0)
    xy = rng.uniform(200.0, 5800.0, size=(t, 2, 2))
    out[:, 1:3, :2] = xy
    out[:, 1:3, 2] = terrain.height(xy[..., 0], xy[..., 1]) + rng.uniform(50.0, 400.0, size=(t, 2))
    return out


def _itm_direct(model: LinkModel, a, b):
    """ITM straight from envs.radio.itm for a -> b: the profile, heights above its end samples."""
    pfl = model.terrain.profile(np.asarray(a[:2]), np.asarray(b[:2]), model.profile_step_m)
    s = model.radio_spec.itm
    return itm_p2p(
        pfl,
        h_tx_m=a[2] - pfl[2],
        h_rx_m=b[2] - pfl[-1],
        climate=s.climate,
        n_0=s.n_0,
        f_mhz=s.f_mhz,
        pol=s.pol,
        epsilon=s.epsilon,
        sigma=s.sigma,
        mdvar=s.mdvar,
        time_pct=s.time_pct,
        location_pct=s.location_pct,
        situation_pct=s.situation_pct,
    )


def test_shapes_single_and_batch(model, ridge_terrain):
    rng = np.random.default_rng(0)
    nodes = _nodes(ridge_terrain, rng, 7)
    rep = model.evaluate(nodes)
    assert isinstance(rep, LinkReport)
    for name in ("loss_db", "margin_db", "hop_up", "warnings", "mode", "distance_m", "height_clipped"):
        assert getattr(rep, name).shape == (7, 6), name
    assert rep.l_max_db.shape == (6,)
    assert rep.chain_up.shape == (7,)
    assert rep.warnings.dtype == np.int64
    assert rep.hop_up.dtype == bool and rep.height_clipped.dtype == bool
    one = model.evaluate(nodes[3])
    assert one.loss_db.shape == (1, 6) and one.chain_up.shape == (1,)
    # The batch is the stack of single evaluations.
    np.testing.assert_array_equal(one.loss_db[0], rep.loss_db[3])
    np.testing.assert_array_equal(one.warnings[0], rep.warnings[3])
    # Consistency of the derived fields.
    np.testing.assert_allclose(rep.margin_db, rep.l_max_db - rep.loss_db)
    np.testing.assert_array_equal(rep.hop_up, rep.loss_db <= rep.l_max_db)
    np.testing.assert_array_equal(rep.chain_up, rep.hop_up.all(axis=1))
    np.testing.assert_array_equal(rep.worst_margin_db >= 0, rep.chain_up)
    d = np.linalg.norm(nodes[:, 1:] - nodes[:, :-1], axis=-1)
    np.testing.assert_allclose(rep.distance_m, np.repeat(d, 2, axis=1))
    assert np.all(np.isin(rep.mode, [1, 2, 3]))
    with pytest.raises(ValueError, match="shape"):
        model.evaluate(nodes[:, :3])
    with pytest.raises(ValueError, match="shape"):
        model.evaluate(np.zeros((4, 2)))


def test_both_directions_match_itm_directly(model, ridge_terrain):
    """Forward = ITM on the profile; reverse = ITM on the reversed profile, heights swapped."""
    rng = np.random.default_rng(1)
    nodes = _nodes(ridge_terrain, rng, 100)
    rep = model.evaluate(nodes)
    for t in range(5):
        for j, (p, q) in enumerate(model.hops):
            r = _itm_direct(model, nodes[t, p], nodes[t, q])
            assert rep.loss_db[t, j] == pytest.approx(r.loss_db, abs=1e-9), (t, j)
            assert rep.warnings[t, j] == int(r.warnings), (t, j)
            assert rep.mode[t, j] == int(r.mode), (t, j)
    asym = np.abs(rep.loss_db[:, 0::2] - rep.loss_db[:, 1::2])
    # ITM is not exactly reciprocal: some hops differ between the two directions, by little.
    assert np.sum(asym > 1e-6) > 0
    assert asym.max() < 3.0
    k = np.unravel_index(np.argmax(asym), asym.shape)
    t, h = int(k[0]), 2 * int(k[1])
    for j in (h, h + 1):
        p, q = model.hops[j]
        assert rep.loss_db[t, j] == pytest.approx(_itm_direct(model, nodes[t, p], nodes[t, q]).loss_db, abs=1e-9)


def test_reverse_uses_reversed_profile_and_swapped_heights(model, ridge_terrain):
    """A hop from a 10 m mast at the foot of the ridge to a UAV: reverse == ITM(b -> a)."""
    g0 = float(ridge_terrain.height(1000.0, 3000.0))
    g1 = float(ridge_terrain.height(4500.0, 3100.0))
    a = np.array([1000.0, 3000.0, g0 + 10.0])
    b = np.array([4500.0, 3100.0, g1 + 30.0])
    nodes = np.array([a, b, b + [300.0, 300.0, 0.0], b + [900.0, 900.0, 0.0]])
    rep = model.evaluate(nodes)
    fwd = _itm_direct(model, a, b)
    rev = _itm_direct(model, b, a)
    assert rep.loss_db[0, 0] == pytest.approx(fwd.loss_db, abs=1e-9)
    assert rep.loss_db[0, 1] == pytest.approx(rev.loss_db, abs=1e-9)
    assert rep.loss_db[0, 0] > float(free_space_loss_db(3500.0, 915.0)) + 20.0  # over the ridge
    loss, warn, mode = model.evaluate_pairs(np.array([a, b]), np.array([b, a]))
    np.testing.assert_allclose(loss, rep.loss_db[0, :2], atol=1e-9)
    np.testing.assert_array_equal(warn, rep.warnings[0, :2])
    np.testing.assert_array_equal(mode, rep.mode[0, :2])


def test_itm_warnings_passed_through(model, ridge_terrain):
    """UAV-UAV hops shorter than 1 km carry ITM's short-path warning (0x0040 = d < 1 km)."""
    g = float(ridge_terrain.height(1000.0, 1000.0))
    nodes = np.array(
        [
            [500.0, 500.0, float(ridge_terrain.height(500.0, 500.0)) + 10.0],
            [1000.0, 1000.0, g + 200.0],
            [1400.0, 1300.0, g + 200.0],
            [5500.0, 5200.0, float(ridge_terrain.height(5500.0, 5200.0)) + 10.0],
        ]
    )
    rep = model.evaluate(nodes)
    assert np.all(rep.warnings[0, 2:4] & 0x0040)
    assert np.all((rep.warnings & ~ITM_WARNING_MASK) == 0)  # no link-model flags here


def test_clipping_never_raises_or_nans(model, ridge_terrain):
    """A UAV on the ground, below it (crashed), and one 0.2 m above it."""
    rng = np.random.default_rng(2)
    nodes = _nodes(ridge_terrain, rng, 3)
    for t, dz in enumerate((0.0, -50.0, 0.2)):
        x, y = nodes[t, 1, :2]
        nodes[t, 1, 2] = float(ridge_terrain.height(x, y)) + dz
    rep = model.evaluate(nodes)
    assert np.all(np.isfinite(rep.loss_db))
    # Node 1 is in hops (0,1), (1,0), (1,2), (2,1) = columns 0..3.
    assert np.all(rep.height_clipped[:, :4])
    assert not np.any(rep.height_clipped[:, 4:])
    # The receiver of (0, 1) and the transmitter of (1, 0) are node 1.
    assert np.all(rep.warnings[:, 0] & FLAG_RX_HEIGHT_CLIPPED)
    assert np.all(rep.warnings[:, 1] & FLAG_TX_HEIGHT_CLIPPED)
    assert not np.any(rep.warnings[:, 0] & FLAG_TX_HEIGHT_CLIPPED)
    # Clipped to 0.5 m: the same loss as a node placed exactly 0.5 m above the ground.
    ref = nodes.copy()
    for t in range(3):
        x, y = ref[t, 1, :2]
        ref[t, 1, 2] = float(ridge_terrain.height(x, y)) + 0.5
    rep_ref = model.evaluate(ref)
    np.testing.assert_allclose(rep.loss_db, rep_ref.loss_db, atol=1e-9)
    # Above ITM's 3000 m ceiling: clipped, flagged, finite.
    high = nodes[:1].copy()
    high[0, 2, 2] = 5000.0
    rep_hi = model.evaluate(high)
    assert rep_hi.height_clipped[0, 2] and np.all(np.isfinite(rep_hi.loss_db))


def test_coincident_and_stacked_nodes(model, ridge_terrain):
    rng = np.random.default_rng(3)
    nodes = _nodes(ridge_terrain, rng, 2)
    nodes[0, 2] = nodes[0, 1]  # two UAVs at the same point
    nodes[1, 2] = nodes[1, 1] + [0.3, 0.0, 250.0]  # stacked: 0.3 m apart horizontally, 250 m vertically
    rep = model.evaluate(nodes)
    assert np.all(np.isfinite(rep.loss_db)) and np.all(np.isfinite(rep.margin_db))
    for t, d in ((0, 1.0), (1, math.hypot(0.3, 250.0))):
        np.testing.assert_allclose(rep.loss_db[t, 2:4], free_space_loss_db(d, 915.0))
        assert np.all(rep.mode[t, 2:4] == MODE_FREE_SPACE)
        assert np.all(rep.warnings[t, 2:4] & FLAG_FREE_SPACE)
        assert np.all(rep.hop_up[t, 2:4])
    assert rep.distance_m[0, 2] == 0.0
    # The other hops are unaffected (ITM modes) and agree with a direct ITM call.
    assert np.all(rep.mode[:, [0, 1, 4, 5]] > 0)
    r = _itm_direct(model, nodes[0, 0], nodes[0, 1])
    assert rep.loss_db[0, 0] == pytest.approx(r.loss_db, abs=1e-9)
    # evaluate_pairs: the same substitute.
    loss, warn, mode = model.evaluate_pairs(nodes[0, 1], nodes[0, 1])
    assert loss[0] == pytest.approx(float(free_space_loss_db(1.0, 915.0)))
    assert mode[0] == MODE_FREE_SPACE and warn[0] & FLAG_FREE_SPACE


def test_non_finite_positions_raise(model, ridge_terrain):
    nodes = _nodes(ridge_terrain, np.random.default_rng(4), 3)
    nodes[2, 1, 0] = np.nan
    with pytest.raises(ValueError, match="step 2, node 1"):
        model.evaluate(nodes)
    with pytest.raises(ValueError, match="non-finite"):
        model.evaluate_pairs(nodes[2, 1], nodes[2, 0])


def test_free_space_floor(ridge_terrain, radio_spec):
    """Nearly vertical hop (a UAV 5 m beside the base mast, 300 m up): ITM measures the 5 m along the
    ground; the optional floor raises the loss to free space over the 3-D distance."""
    plain = LinkModel(ridge_terrain, radio_spec, [STATION, UAV, UAV, STATION])
    floored = LinkModel(ridge_terrain, radio_spec, [STATION, UAV, UAV, STATION], free_space_floor=True)
    g = float(ridge_terrain.height(500.0, 500.0))
    nodes = np.array(
        [
            [500.0, 500.0, g + 10.0],
            [505.0, 500.0, g + 310.0],
            [1500.0, 1200.0, g + 300.0],
            [5500.0, 5200.0, float(ridge_terrain.height(5500.0, 5200.0)) + 10.0],
        ]
    )
    a, b = plain.evaluate(nodes), floored.evaluate(nodes)
    fs = float(free_space_loss_db(math.hypot(5.0, 300.0), 915.0))
    assert a.loss_db[0, 0] < fs - 10.0  # ITM alone: far below free space over 300 m
    assert b.loss_db[0, 0] == pytest.approx(fs)
    assert b.warnings[0, 0] & FLAG_FREE_SPACE_FLOOR
    assert np.all(b.loss_db >= a.loss_db)


def test_large_batch_matches_steps(model, ridge_terrain):
    """T = 100 (600 directed links: ITM's multi-threaded kernel when numba has threads) equals
    the step-by-step evaluation bit for bit."""
    nodes = _nodes(ridge_terrain, np.random.default_rng(6), 100)
    rep = model.evaluate(nodes)
    for t in (0, 37, 99):
        one = model.evaluate(nodes[t])
        np.testing.assert_array_equal(one.loss_db[0], rep.loss_db[t])
        np.testing.assert_array_equal(one.warnings[0], rep.warnings[t])
        np.testing.assert_array_equal(one.mode[0], rep.mode[t])


def test_itm_error_names_the_hop(radio_spec):
    """Terrain at 8 km: ITM's surface refractivity N_s = N_0 exp(-h / 9460 m) drops below its
    limit of 150 N-units, an error ITM raises; the link model names the step and hop."""
    high = Terrain.from_array(np.full((50, 50), 8000.0), 30.0)
    lm = LinkModel(high, radio_spec, [STATION, UAV, UAV, STATION])
    nodes = np.array([[100.0, 100.0, 8010.0], [500.0, 500.0, 8300.0], [900.0, 900.0, 8300.0], [1400.0, 1400.0, 8010.0]])
    with pytest.raises(LinkError, match=r"hop 0 \(node 0 -> node 1\).*refractivity"):
        lm.evaluate(nodes)
    with pytest.raises(LinkError, match=r"step 0, hop 0 \(node 0 -> node 1\)"):
        lm.evaluate(np.stack([nodes, nodes]))
    with pytest.raises(LinkError):
        lm.evaluate_pairs(nodes[0], nodes[1])


@settings(max_examples=30, deadline=None)
@given(
    xy=st.lists(st.floats(-500.0, 6500.0), min_size=8, max_size=8),
    z=st.lists(st.floats(-100.0, 3500.0), min_size=4, max_size=4),
)
def test_never_nan(model, xy, z):
    nodes = np.column_stack([np.reshape(xy, (4, 2)), z])
    rep = model.evaluate(nodes)
    assert np.all(np.isfinite(rep.loss_db))
    assert np.all(np.isfinite(rep.margin_db))


# --------------------------------------------------------------------------------------------
# The paper scenario on the embedded terrain
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario(PAPER)
    return sc, build_link_model(World(sc))


def test_paper_model_basics(paper):
    sc, lm = paper
    np.testing.assert_allclose(lm.l_max_db, hop_budgets_from_radios(sc.radio, sc.radios))
    assert lm.profile_step_m == World(sc).terrain.resolution_m
    st_m = World(sc).stations_m
    # The antenna heights ITM sees at the stations are exactly the masts.
    nodes = np.vstack([st_m[0], sc.starts_m, st_m[1]])
    pfl = lm.terrain.profile(nodes[0, :2], nodes[1, :2], lm.profile_step_m)
    assert nodes[0, 2] - pfl[2] == pytest.approx(sc.base.antenna_height_m, abs=1e-9)
    rep = lm.evaluate(nodes)
    assert np.all(np.isfinite(rep.loss_db))


def test_paper_direct_link_fails(paper):
    """The hills on the 6.4 km base-target path fail its 117 dB budget, in both directions,
    although free space over the same distance would close it with about 9 dB to spare.

    Measured (915 MHz, 10 m masts): 120.15 / 120.14 dB, margin -3.2 dB; a ridge at about 2.7 km
    from the base just grazes the straight line (ITM's mode 1: its mode is decided by the
    smooth-earth horizon, not by the terrain horizons), A_ref = 12.3 dB over free space."""
    sc, lm = paper
    link = lm.station_link()
    assert lm.station_link() is link  # cached
    np.testing.assert_allclose(link.l_max_db, 117.0, atol=0.05)
    assert link.distance_m == pytest.approx(6403, abs=5)
    fs = float(free_space_loss_db(link.distance_m, sc.radio.itm.f_mhz))
    assert fs < link.l_max_db[0] - 8.0
    print(
        f"\ndirect link: loss {link.loss_db.round(2)} dB (free space {fs:.2f} dB), budget "
        f"{link.l_max_db.round(2)} dB, margin {link.margin_db.round(2)} dB, mode {link.mode}, "
        f"warnings {[hex(int(w)) for w in link.warnings]}"
    )
    assert not np.any(link.up)
    assert np.all(link.loss_db > fs + 6.0)  # the terrain, not the distance, breaks it
    s = World(sc).stations_m
    loss, _, _ = lm.evaluate_pairs(s, s[::-1])
    np.testing.assert_array_equal(loss, link.loss_db)


def _chain_search(sc, n_along=15, n_across=13, z_levels=(300.0, 350.0, 400.0, 450.0)):
    """Candidate placements: UAV 1 (next to the base) and UAV 2 (next to the target) on a grid of
    points from 15 % to 85 % of the way from the base to the target and +-1.5 km across the line,
    at the given altitudes, UAV 2 at least 10 % further along than UAV 1. Every candidate respects
    the area, the no-fly box (x, y in [3500, 5000]), d_TIN = 100 m of ground clearance and the
    150 m collision box. Returns (n, 4, 3) node positions."""
    t = World(sc).terrain
    s = World(sc).stations_m
    base, target = s[0, :2], s[1, :2]
    line = target - base
    length = float(np.linalg.norm(line))
    u = line / length
    nrm = np.array([-u[1], u[0]])
    f, off = np.meshgrid(np.linspace(0.15, 0.85, n_along), np.linspace(-1500.0, 1500.0, n_across))
    xy = base + f.reshape(-1, 1) * line + off.reshape(-1, 1) * nrm
    ground = t.height(xy[:, 0], xy[:, 1])
    a = sc.area
    ok_xy = (xy[:, 0] >= a.x_min) & (xy[:, 0] <= a.x_max) & (xy[:, 1] >= a.y_min) & (xy[:, 1] <= a.y_max)
    cand = np.array(
        [
            (x, y, z)
            for (x, y), g, ok in zip(xy, ground, ok_xy)
            for z in z_levels
            if ok and g + sc.safety.d_tin_m <= z <= a.z_max
        ]
    )
    cand = cand[~np.any([b.contains(cand, strict=False) for b in sc.no_fly], axis=0)]
    frac = (cand[:, :2] - base) @ u / length
    i1, i2 = np.nonzero(frac[:, None] < frac[None, :] - 0.1)
    apart = np.any(np.abs(cand[i1] - cand[i2]) >= np.asarray(sc.safety.collision_box_m), axis=1)
    i1, i2 = i1[apart], i2[apart]
    nodes = np.empty((i1.size, 4, 3))
    nodes[:, 0] = s[0]
    nodes[:, 1] = cand[i1]
    nodes[:, 2] = cand[i2]
    nodes[:, 3] = s[1]
    return nodes


def _check_chain_search(sc, lm, nodes):
    rep = lm.evaluate(nodes)
    assert np.all(np.isfinite(rep.loss_db))
    n_up = int(rep.chain_up.sum())
    best = int(np.argmax(rep.worst_margin_db))
    print(
        f"\n{n_up} of {nodes.shape[0]} placements close all 6 directed hops; best worst-margin "
        f"{rep.worst_margin_db[best]:.2f} dB at UAV1 {nodes[best, 1].round(0)}, UAV2 "
        f"{nodes[best, 2].round(0)}; losses {rep.loss_db[best].round(2)}, margins "
        f"{rep.margin_db[best].round(2)}, modes {rep.mode[best]}"
    )
    assert n_up >= 1
    t = World(sc).terrain
    for p in nodes[best, 1:3]:
        assert not any(b.contains(p, strict=False) for b in sc.no_fly)
        assert p[2] >= float(t.height(p[0], p[1])) + sc.safety.d_tin_m
    return rep, best


def test_paper_some_placement_closes_the_chain(paper):
    """A coarse grid (a few thousand placements) at 300-450 m: some placement closes all 6 hops."""
    sc, lm = paper
    nodes = _chain_search(sc, n_along=8, n_across=7, z_levels=(300.0, 375.0, 450.0))
    assert nodes.shape[0] > 500
    _check_chain_search(sc, lm, nodes)


@pytest.mark.slow
def test_paper_chain_search_dense(paper):
    """The dense grid (about 160,000 placements, 300-450 m in 50 m steps) behind the numbers
    quoted for the paper scenario."""
    sc, lm = paper
    nodes = _chain_search(sc)
    rep, best = _check_chain_search(sc, lm, nodes)
    assert rep.worst_margin_db[best] > 3.0
