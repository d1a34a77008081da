# The paper's section V scenario (Grotli & Johansen), Tables I and V, on the embedded terrain.
#
# The paper flies over Trondheim (63.40 N, 10.32 E), which SRTM does not cover (it ends at 60 N).
# We place its 7 km x 7 km area on a real SRTM3 coast-and-hills window in SE Scotland (tile
# N55W003, see envs/data/terrain/PROVENANCE.md), chosen so that hills block the direct
# base-target path, as in the paper. Positions are local ENU metres about the origin (the area's
# south-west corner); z is altitude above the DEM's datum (EGM96 geoid).
name: paper
description: >
  Two UAVs relay between a base station and a target without line of sight (paper section V),
  horizon 150 s at 3 s (section V-C), Table I MILP parameters, Table V radio budget.
terrain:
  dem: "embedded:N55W003_lothian"
  origin: {lat_deg: 55.8800, lon_deg: -2.3717, h_m: 0.0}   # envs.data.terrain.DEFAULT_WINDOW
  resolution_m: 30.0
  margin_m: 300.0
area: {x_min: 0.0, x_max: 7000.0, y_min: 0.0, y_max: 7000.0, z_min: 0.0, z_max: 500.0}   # (13)-(15), Table I
time: {dt_s: 3.0, horizon_s: 150.0}                                                       # section V-C
# The paper gives the stations as (6000, 1000, 150) and (2000, 6000, 10) on its own terrain; here
# they stand on our ground with a 10 m mast.
base:
  name: base
  position_m: [6000.0, 1000.0]
  antenna_height_m: 10.0
  radio: {tx_power_dbm: 37.0, gain_tx_dbi: 6.0, gain_rx_dbi: 6.0, noise_figure_db: 8.0}      # Table V, node 0
target:
  name: target
  position_m: [2000.0, 6000.0]
  antenna_height_m: 10.0
  radio: {tx_power_dbm: 37.0, gain_tx_dbi: 6.0, gain_rx_dbi: 6.0, noise_figure_db: 8.0}      # Table V, node 3
# Vehicle p = 1 is the northernmost (section V); it is first in chain order, next to the base.
uavs:
  - name: uav_0
    start_m: [6000.0, 5500.0, 250.0]
    v_min_mps: 6.0
    v_max_mps: 33.0
    v_cruise_mps: 25.0
    t_p: 0.1
    r_acc: [0.01, 0.01, 0.01]
    g_p: 0.01
    radio: {tx_power_dbm: 27.0, gain_tx_dbi: 3.0, gain_rx_dbi: 3.0, noise_figure_db: 8.0}    # Table V, node 1
  - name: uav_1
    start_m: [6000.0, 5000.0, 250.0]
    v_min_mps: 6.0
    v_max_mps: 25.0
    v_cruise_mps: 21.0
    t_p: 0.1
    r_acc: [0.01, 0.01, 0.01]
    g_p: 0.01
    radio: {tx_power_dbm: 27.0, gain_tx_dbi: 3.0, gain_rx_dbi: 3.0, noise_figure_db: 8.0}    # Table V, node 2
no_fly:                                                                                    # section V
  - {x_min: 3500.0, x_max: 5000.0, y_min: 3500.0, y_max: 5000.0, z_min: 0.0, z_max: 500.0}
safety:
  collision_box_m: [150.0, 150.0, 150.0]   # d_x, d_y, d_z, Table I
  d_tin_m: 100.0                           # Table I
radio:
  # Table V: B = 20 MHz, C = 8 Mbit/s needs SNR 25 dB (section V-C). Johnson noise kTB at 290 K
  # gives -174 dBm/Hz + 73 dB = -101 dBm, Table V's N^J.
  bandwidth_mhz: 20.0
  capacity_mbps: 8.0
  snr_model: table
  snr_db: 25.0
  fade_margin_db: 0.0
  temperature_k: 290.0
  profile_step_m: null        # null: the terrain resolution
  itm:
    # The paper does not state the carrier. With Table V's budgets the weakest hops (UAV -> UAV,
    # 101 dB; UAV -> ground, 104 dB) close in free space over at most about
    # 10^((L - 32.45 - 20 log10 f_MHz) / 20) km: at 2.4 GHz that is 1.1 km + 2 x 1.6 km, too little
    # for the 6.4 km base-target distance, while at 915 MHz (the 902-928 MHz ISM band, wide enough
    # for a 20 MHz channel and used for long-range UAV data links) it is 2.9 + 2 x 4.1 km. The direct
    # 6.4 km link (117 dB budget, 107.8 dB in free space) then fails only because of the terrain: a
    # plateau rises about 120 m above the line between the masts and ITM adds some 60 dB, the
    # paper's situation. tests/test_link.py checks both facts on this terrain.
    f_mhz: 915.0
    pol: 1            # vertical: omnidirectional whips/dipoles on UAVs and masts
    climate: 6        # maritime temperate, over land (coastal Scotland; coastal Norway alike)
    n_0: 301.0        # SPLAT!'s default surface refractivity, N-units
    epsilon: 15.0     # SPLAT!'s default average ground
    sigma: 0.005      # S/m, SPLAT!'s default average ground
    mdvar: 12         # mobile mode, location variability eliminated: the terrain profile is known
    time_pct: 50.0    # medians, as SPLAT!'s defaults; raise these (or fade_margin_db) for reliability
    location_pct: 50.0
    situation_pct: 50.0
milp:                 # Table I and section V-C
  d_vel: 8
  d_con: 8
  alpha_vel: 1.05     # not given in the paper; "slightly greater than one"
  gamma_chain: 60.0
  r_con_init_m: 4500.0
  r_con_step_m: 100.0   # r_con of section V-C (Table I lists 50)
  eps_con_m: 0.001
  epsilon_chain: null   # bound (46) off by default
  gravity_sign: climb   # charge for climbing, as the text means; "paper" reproduces eq. (12) as printed
  # The paper's coarse TIN (Fig. 3b), 16 vertices: an upper bound of this terrain that leaves both
  # starts above TIN + d_TIN (tests/test_scenario.py), so it is kept and the plan stays the paper's.
  tin: {max_vertices: 16, tolerance_m: null, focus_tolerance_m: null, bound: upper}
penalties:            # environment only, per UAV and step; not part of J
  area: 100.0
  no_fly: 100.0
  collision: 100.0
  ground: 100.0
  terminate_on: [crash]
