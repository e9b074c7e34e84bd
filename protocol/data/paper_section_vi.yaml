# The paper's Section VI scenario ("LAWNs Meet SWIPT", Table I and Section VI text).
# Values the paper gives are marked [paper]; every other value is our choice, justified beside it.
name: paper-section-vi
seed: 7                      # any fixed seed; every random draw in a run derives from it

origin:                      # geodetic position of the plane's (0, 0); the paper has none.
  lat_deg: 47.397742         # ArduPilot/PX4 SITL's customary home (Zurich), so MAVLink tools
  lon_deg: 8.545594          # show the flight on a map near where SITL users expect it
  alt_m: 488.0

airspace:                    # [paper] 0.5 km x 0.5 km
  x_min_m: 0.0
  x_max_m: 500.0
  y_min_m: 0.0
  y_max_m: 500.0

base_station:
  position_m: [200.0, 200.0] # [paper] g
  height_m: 5.0              # [paper] H_g
  n_antennas: 6              # [paper] N_t
  spacing_wavelengths: 0.5   # [paper] d = lambda / 2
  pmax_dbm: 40.0             # [paper] P_max = 40 dBm (10 W)
  noise_dbm: -80.0           # [paper] sigma_k^2
  processing_noise_dbm: -80.0  # [paper] sigma_p^2
  beta0_db: -30.0            # [paper] beta_0

uas:                         # [paper] starts, shared destination [1, 1] m, H_k = 20 m, eta_k = 0.8
  - id: 1
    start_m: [500.0, 230.0]
    destination_m: [1.0, 1.0]
    altitude_m: 20.0
    eh_efficiency: 0.8
    battery: &battery        # a 250-g class multirotor pack: 3S 2200 mAh ~ 88 kJ, half full,
      capacity_j: 88000.0    # drawing ~60 W in cruise; harvested power (microwatts) is then
      initial_soc: 0.5       # visible in the energy log but not in the state of charge, which
      propulsion_power_w: 60.0  # is the physical truth of SWIPT at these ranges
  - id: 2
    start_m: [100.0, 500.0]
    destination_m: [1.0, 1.0]
    altitude_m: 20.0
    eh_efficiency: 0.8
    battery: *battery
  - id: 3
    start_m: [400.0, 500.0]
    destination_m: [1.0, 1.0]
    altitude_m: 20.0
    eh_efficiency: 0.8
    battery: *battery

# [paper] Table I positions, radii and static/mobile status. The paper gives no velocities:
# each mobile zone gets 1-2 m/s (a slow surveillance or emergency asset) aimed so that it
# crosses a UAS path while that UAS passes (flights last ~60 s at the cruise speed below);
# directions chosen from the planned paths so each mobile zone meets a UAS (min clearance 6-15 m).
# margin_m: a 5 m separation buffer, about 2 s of flight at the worst wind gust.
nfz:
  - {name: NFZ1, centre_m: [140.0, 200.0], radius_m: 30.0, velocity_mps: [0.0, 0.0], margin_m: 5.0}
  - {name: NFZ2, centre_m: [250.0, 350.0], radius_m: 26.0, velocity_mps: [2.0, 0.0], margin_m: 5.0}    # east, across UAS 3's path as it passes (~15 s)
  - {name: NFZ3, centre_m: [250.0, 110.0], radius_m: 34.0, velocity_mps: [-1.06, -1.06], margin_m: 5.0}  # south-west (1.5 m/s), into UAS 1's descent
  - {name: NFZ4, centre_m: [100.0, 400.0], radius_m: 28.0, velocity_mps: [-1.5, 0.0], margin_m: 5.0}  # west, across UAS 2's descent
  - {name: NFZ5, centre_m: [400.0, 300.0], radius_m: 30.0, velocity_mps: [0.0, 0.0], margin_m: 5.0}
  - {name: NFZ6, centre_m: [300.0, 200.0], radius_m: 22.0, velocity_mps: [-2.0, 0.0], margin_m: 5.0}  # west, across UAS 3's track (~35 s)

stream:
  c0: 5.0                    # [paper] C_0
  cv: 1.2                    # [paper] C_v
  theta1_rad: 0.5235987755982988  # [paper] pi/6
  theta2_rad: 2.6179938779914944  # [paper] 5 pi/6
  cruise_speed_mps: 10.0     # the raw sink speed is C0/r (0.05 m/s at 100 m), so the field
                             # gives direction only; 10 m/s is a typical small-UAS cruise
  arrival_radius_m: 10.0     # slow down inside, and "arrived" within, 10 m of the destination
  superposition: sink_once   # the sink counted once (NOTES 3); "paper" sums it per NFZ
  source_at_start: false     # the paper's optional source term at the start point
  max_duration_s: 180.0      # give up integrating a reference after 3 minutes

control:
  dt_s: 0.1                  # 10 Hz slots: the usual rate of MAVLink offboard setpoints
  horizon: 10                # [paper] N_c = 10 (the paper also uses 20)
  q: [1.0, 1.0, 1.0, 1.0]    # [paper] Q = I (diagonal given)
  r: [1.0, 1.0]              # [paper] R = I
  qf: [1.0, 1.0, 1.0, 1.0]   # [paper] Q_f = I
  u_min_mps2: [-4.0, -4.0]   # ~0.4 g of planar acceleration, within a small multirotor's reach
  u_max_mps2: [4.0, 4.0]
  du_min_mps2: [-1.0, -1.0]  # per-slot increment: 10 m/s^3 of jerk at dt = 0.1 s
  du_max_mps2: [1.0, 1.0]
  min_speed_mps: 1.0         # the model divides by v (theta-dot = .../v): keep v >= 1 m/s
  max_speed_mps: 16.0        # airframe limit, above cruise plus the strongest gust
  keep_out: true             # our NFZ keep-out rows in the QP (the paper has none)

link:
  blocklength: 1024          # channel uses per command block (~1 ms at 1 MHz: still short-packet).
                             # The LAWN_SLOT_COMMAND frame is 61 bytes signed (488 bits; signing
                             # is on by default), so D/l = 0.477 bit/use (0.375 unsigned, 384
                             # bits). With the paper's vertical-axis AoD the
                             # three channels are nearly collinear beyond ~100 m: at l = 256
                             # (D/l = 1.5, g_min = 2.4) the BS could serve only 1-2 of 3 UAS
                             # at once; at 1024 every slot of the default flight is feasible
  target_eps: 0.001          # block error target 1e-3: a URLLC-class control link; about two
                             # of the ~1900 command blocks of the default flight fail
  se_threshold_bps_hz: 0.0   # configured SE floor; R_req = max(R_st, D/l, this). 0: the
                             # command frame itself sets the rate (D/l), so the link runs at
                             # the target eps and decode failures do occur; Fig. 9's sweep
                             # raises it
  pe_min_dbm: -60.0          # P^e_min = 1 nW: reachable at every point of the airspace at
                             # P_max with power shared by three UAS (worst case ~ -36 dBm)
  fbl_formula: correct       # normal approximation with log2(e) (NOTES 1); "paper" is literal
  decode_failure_policy: hold  # on a failed decode, keep applying the last command

wind:
  mean_mps: [-1.5, 1.0]      # a steady 1.8 m/s breeze from the east-south-east
  gust_sigma_mps: 0.6        # Ornstein-Uhlenbeck gust per axis: light turbulence
  gust_tau_s: 3.0            # correlation time of the gusts
