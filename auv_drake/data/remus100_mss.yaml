# REMUS 100 as modelled in Fossen's MSS Python Vehicle Simulator: an independent plant model
# (docs/design.md section 2.1), mapped onto the 5-DOF model and the layout of remus100.yaml.
# Source: T. I. Fossen, MSS Python Vehicle Simulator, src/python_vehicle_simulator/vehicles/remus100.py
# and lib/gnc.py (github.com/cybergalactic/PythonVehicleSimulator); model of Fossen (2021), "Handbook of
# Marine Craft Hydrodynamics and Motion Control", 2nd ed., Wiley, section 8.4.2, with the drag
# coefficient of Allen, Vorus and Prestero (2000). The facts (dimensions, coefficients, formulas) are
# MSS's; the numbers below are derived from them as written next to each one.
# Frame: origin at the centre of buoyancy (MSS's CO, r_bb = 0); body x forward, y starboard, z down.
#
# MSS inputs: L = 1.6 m, D = 0.19 m, rho = 1026 kg/m^3, g = 9.81 m/s^2, a = L/2, b = D/2,
# r_bg = (0, 0, 0.02) m, hull wetted "wing" area S = 0.7 L D, Cd = 0.42 (Allen et al. 2000),
# prolate-spheroid mass m = 4/3 pi rho a b^2 and inertia Ix = 2/5 m b^2, Iy = Iz = 1/5 m (a^2 + b^2)
# about the CG; added mass from Lamb's k-factors, MA = diag(m k1, m k2, m k2, ., k' Iy, k' Iy) with
# k1 = 0.027036, k2 = 0.948702, k' = 0.850647 (e = sqrt(1 - (b/a)^2)).
#
# How MSS's model maps onto ours (each approximation is a difference between this plant and MSS):
#  - roll is neglected (p = phi = 0) as in the rest of the 5-DOF model; MSS's propeller roll torque
#    K_prop and roll added inertia (r44 = 0.3) therefore do not appear;
#  - the propeller (rpm, Wageningen KT/KQ, thrust deduction t = 0.1) is replaced by our direct surge
#    force F_x, and MSS's first-order fin and propeller lags (T = 1 s) are not modelled (our
#    controllers command the fins directly, rate-limited per control period);
#  - rigid-body Coriolis: MSS's m2c(M_RB, nu_r) with r_bg = (0, 0, z_g) and p = 0 is exactly our
#    rigid-body part of h (X: m(vr - wq), Y: -m(ur + z_g qr), Z: m(uq + z_g q^2), M: m z_g(vr - wq));
#  - added-mass Coriolis: MSS's m2c(M_A, nu_r) with the Munk entries CA[4][0], CA[4][3], CA[5][0],
#    CA[5][1] set to zero leaves, with p = 0: X = A2 v r - A3 w q (our X_vr, X_wq), Y = -A1 u r
#    (Y_ur), Z = A1 u q (Z_uq) and M = -A1 u w (M_uw; the zeroed entry removes only the A3 part of
#    the Munk moment (A3 - A1) u w), N = 0 (the yaw Munk moment is removed entirely);
#  - linear damping D = diag(M11/T_surge, M22/T_sway, M33/T_heave, ., M55 2 zeta_pitch w_pitch,
#    M66/T_yaw) with T_surge = T_sway = T_heave = 20 s, T_yaw = 5 s, zeta_pitch = 0.8,
#    w_pitch = sqrt(W z_g / M55) = 0.90299 rad/s; the surge, sway and yaw entries fade as
#    exp(-3 U_r), U_r = |(u_r, v_r, w_r)| (section linear_damping);
#  - cross-flow drag: MSS's strip sum (gnc.crossFlowDrag) on sway and yaw only, 21 stations
#    x = -L/2 ... L/2 each weighted by L/20 (kept as MSS sums it: the stations span one strip more than
#    the hull), 2-D coefficient from Hoerner's curve at B/(2T) = 0.5 (B = T = D): 1.197729;
#    MSS has no cross-flow drag in heave and pitch, so Z_ww, Z_qq, M_ww, M_qq are 0;
#  - hull lift and drag: MSS's gnc.forceLiftDrag (Beard and McLain 2012) in the vertical plane
#    only, span D, area S, C_D0 = Cd pi b^2 / S, Oswald e = 0.7; it also carries the axial drag
#    (X_uu = 0 here: at alpha = 0 the drag is 1/2 rho S C_D0 u^2 = 6.109 u^2 N against Prestero's
#    1.62 u^2). MSS has no horizontal-plane hull lift, so Y_uv = N_uv = 0;
#  - fins: MSS's rudder Y_r = -1/2 rho U_rh^2 A_r CL_r delta_r at x_r = -a and stern planes
#    Z_s = -1/2 rho U_rv^2 A_s CL_s delta_s at x_s = -a, A_r = 0.10 * 0.05 m^2, A_s = 2 * 0.10 * 0.05 m^2,
#    CL_r = 0.5, CL_s = 0.7. Our rudder sign is the opposite of MSS's (here delta_r > 0 turns the nose
#    to port, as in remus100.yaml): Y_uudr = +1/2 rho A_r CL_r, N_uudr = x_r Y_uudr. MSS writes the
#    stern-plane moment as x_s Z_s; a force Z at x gives the pitch moment -x Z (as its rudder's
#    N = x_r Y_r does in yaw), so we take the tail-fin sign M_uuds = -x_s Z_uuds, which is also the
#    sign of Prestero's M_uuds (delta_s > 0: nose down). The fin speed is u_r^2 here, not MSS's
#    u_r^2 + v_r^2 (or + w_r^2): the same to within (v/u)^2;
#  - fin drag X = -1/2 rho U^2 A CL delta^2 (MSS uses the lift coefficient) with u_r^2 as above;
#  - the design uncertainty delta_CD scales this h as it scales Prestero's (section 2.5).
# Open loop at u = 1 m/s this vehicle is stable in both planes (no yaw Munk moment, linear damping).

vehicle: REMUS 100 (MSS Python Vehicle Simulator)
rho: 1026.0            # kg/m^3 (MSS)
mass: 31.0293850       # m = 4/3 pi rho a b^2, kg
weight: 304.398267     # W = m g, N
buoyancy: 304.398267   # B = W (MSS), N
length: 1.6            # m (MSS)
diameter: 0.19         # m (MSS)
inertia: {Ixx: 0.124428, Iyy: 4.040181, Izz: 4.027769}   # about the CB (MSS's M_RB in the CO): Ix + m z_g^2, Iy + m z_g^2, Iz; kg m^2
r_g: [0.0, 0.0, 0.02]     # r_bg, m (MSS)
r_b: [0.0, 0.0, 0.0]      # r_bb (MSS)

added_mass:            # -MA diagonal (MSS: MA = diag(m k1, m k2, m k2, ., k' Iy, k' Iy)), no cross terms
  X_udot: -0.8389086   # -m k1 = -A1
  Y_vdot: -29.437637   # -m k2 = -A2
  Y_rdot: 0.0
  Z_wdot: -29.437637   # -m k2 = -A3
  Z_qdot: 0.0
  M_wdot: 0.0
  M_qdot: -3.4262101   # -k' Iy = -A5
  N_vdot: 0.0
  N_rdot: -3.4262101   # -k' Iy = -A6

added_mass_cross:      # added-mass Coriolis, see the header
  X_wq: -29.437637     # -A3
  X_qq: 0.0
  X_vr: 29.437637      # A2
  X_rr: 0.0

quadratic_drag:        # none in Prestero's form: axial drag in hull_lift_drag, sway/yaw in crossflow_drag
  X_uu: 0.0
  Y_vv: 0.0
  Y_rr: 0.0
  Z_ww: 0.0
  Z_qq: 0.0
  M_ww: 0.0
  M_qq: 0.0
  N_vv: 0.0
  N_rr: 0.0

lift:                  # added-mass terms MSS keeps (header); hull lift in hull_lift_drag
  Y_uv: 0.0
  Y_ur: -0.8389086     # -A1
  Z_uw: 0.0
  Z_uq: 0.8389086      # A1
  M_uw: -0.8389086     # -A1 (the part of the Munk moment MSS keeps)
  M_uq: 0.0
  N_uv: 0.0
  N_ur: 0.0

fins:                  # force = coeff * u^2 * delta (signs as in remus100.yaml, see header)
  Y_uudr: 1.2825       # 1/2 rho A_r CL_r, kg/(m rad)
  N_uudr: -1.026       # x_r Y_uudr, x_r = -0.8 m, kg/rad
  Z_uuds: -3.591       # -1/2 rho A_s CL_s, kg/(m rad)
  M_uuds: -2.8728      # -x_s Z_uuds with x_s = -0.8 m, kg/rad
  physical_limit_deg: 30.0   # MSS deltaMax_r = deltaMax_s

fin_drag:              # X = coeff * u^2 * delta^2
  X_uudrdr: -1.2825    # -1/2 rho A_r CL_r, kg/(m rad^2)
  X_uudsds: -3.591     # -1/2 rho A_s CL_s, kg/(m rad^2)

linear_damping:        # force = coeff * exp(-fade * U_r) * velocity (MSS D matrix, negated)
  X_u: -1.5934147      # -M11/T_surge, M11 = m + A1, kg/s
  Y_v: -3.0233511      # -M22/T_sway, M22 = m + A2, kg/s
  Z_w: -3.0233511      # -M33/T_heave, kg/s (MSS does not fade the heave entry)
  M_q: -10.787267      # -M55 2 zeta_pitch w_pitch, M55 = Iy + m z_g^2 + A5, kg m^2/s
  N_r: -1.4907959      # -M66/T_yaw, M66 = Iz + A6, kg m^2/s
  fade_s_m: {X_u: 3.0, Y_v: 3.0, N_r: 3.0}   # exp(-3 U_r) (MSS), s/m

crossflow_drag:        # MSS gnc.crossFlowDrag(L, D, D, nu_r): sway and yaw only
  rho: 1026.0
  draft: 0.19          # T = D
  cd_2d: 1.1977288     # Hoerner's 2-D coefficient at B/(2T) = 0.5 (MSS's table, linear interpolation)
  length: 1.6
  strips: 20           # 21 stations, each weighted by length/strips (as MSS sums)

hull_lift_drag:        # MSS gnc.forceLiftDrag(D, S, CD_0, alpha, U_r)
  area: 0.2128         # S = 0.7 L D, m^2
  span: 0.19           # b = D, m
  cd0: 0.05595962      # C_D0 = Cd pi (D/2)^2 / S with Cd = 0.42
  oswald_efficiency: 0.7
  rho: 1026.0
