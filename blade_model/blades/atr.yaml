# ATR-equivalent uniform blade (NASA/Army/MIT Active Twist Rotor), after Traugott, Patil &
# Holzapfel, Section 3. The paper's cross-sectional data (from a cross-sectional analysis) are
# not published, so this is an *equivalent* uniform blade:
#  - geometry, actuation and rotor speed are the paper's (Section 3.1, tables.json
#    "atr_configuration");
#  - EI2, EI3, GJ, GA2, GA3 are fitted with the paper's own 12-element discretization to the
#    0 rad/s column of Table 3 (all 11 modes) by scripts/calibrate_atr.py;
#  - mu is set by the steady root tension of Fig. 5 (about 3.5 kN at 72 rad/s:
#    mu * omega^2 * R^2 / 2 = 3.5 kN gives mu = 0.70 kg/m);
#  - the 72 rad/s column of Table 3 is NOT used in the fit: it is the independent check
#    (`blade validate` prints both columns with % differences).
name: atr-equivalent
span: 1.397            # m, blade radius (Section 3.1); root on the rotor axis, so the tip
                       # acceleration omega^2 R = 72^2 * 1.397 = 738 g (the paper: 738.5 g)
elements: 12           # "discretized using 12 equidistant finite elements" (Section 3.2)
section:
  stiffness:
    # Axial stiffness: not in Table 3. Thin E-glass/S-glass skins (~0.35 mm x ~220 mm
    # perimeter at ~20 GPa) give ~1.5e6 N; it also puts ext1 between bf6 and tors3 at
    # 72 rad/s, the order of the paper's Table 4 (modes 11-13: bf6, ext1, tors3).
    EA: 1.5e6          # N
    GA2: 2.087e5       # N, chordwise shear (fitted; ~ skins' shear area x G)
    GA3: 2.296e4       # N, flapwise shear (fitted; ~ web area x G of the 0/90 E-glass web)
    GJ: 46.34          # N m^2 (fitted: tors1, tors2)
    EI2: 40.35         # N m^2, flap bending (fitted: bf1-bf6)
    EI3: 1091.0        # N m^2, chord bending (fitted: bc1-bc3)
    # Couplings the paper describes ("bending-extension and shear-torsion", Section 3.1),
    # from section geometry (b2 points to the leading edge, reference line at 25 % chord):
    # the tension centre 2 mm aft of the reference line couples extension with chordwise
    # bending; the shear centre 3 mm ahead of it couples flapwise shear with torsion.
    tension_center: [-2.0e-3, 0.0]   # m (e2, e3)
    shear_center: [3.0e-3, 0.0]      # m (d2, d3)
  mass_per_length: 0.70              # kg/m (root tension of Fig. 5, see above)
  # Mass centre 1 mm aft of the reference line (lead balance blocks at the leading edge and
  # web, Section 3.1, balance the section close to the quarter chord): inertial
  # extension/chord-bending and flap/torsion coupling.
  mass_center_offset: [-1.0e-3, 0.0] # m (xi2, xi3)
  # I11 = mu (c/4)^2 with c = 107.7 mm (radius of gyration a quarter chord); I22 from the
  # thickness (NACA 0012: radius of gyration ~2.6 mm); I33 = I11 - I22 (thin section).
  inertia: {I11: 5.075e-4, I22: 4.732e-6, I33: 5.028e-4}   # kg m
motion:
  angular_velocity: [0.0, 0.0, 72.0]  # rad/s, nominal rotor speed 11.46 Hz about b3
  root_velocity: [0.0, 0.0, 0.0]      # m/s (root on the axis)
actuators:
  # 24 AFCs: 6 stations along the span, each spanning 2 elements, 4 AFCs per station
  # (upper-front, upper-aft, lower-front, lower-aft; alternating +-45 deg), +-1500 V.
  stations: 6
  elements_per_station: 2
  afcs_per_station: 4
  max_voltage: 1500.0                 # V
  # Generalized strains at full voltage in the matching pattern (Section 3.1).
  max_strain: {gamma1: 5.5e-5, kappa1: 2.3e-2, kappa2: 1.2e-2, kappa3: 5.1e-4}
sensors:
  # One self-sensing strain channel per AFC (24 channels), reading the station's mean
  # generalized strain in that AFC's pattern, actuation strain included (Eq. 18 feed-through).
  gain: 4.0          # V per unit normalized strain: an AFC at full voltage reads 1 V
  noise_std: 1.0e-3  # V (1 mV, ~0.1 % of full scale; a 16-bit ADC on +-10 V has 0.3 mV LSB)
  # Analog anti-aliasing filter in front of the 1 kHz sampler (the paper models none): a
  # 2nd-order Butterworth at 200 Hz, a fifth of the loop rate. Chosen by
  # `python bench/bench_sensor_filter.py`: among the filters tried (none; 2nd order at 150,
  # 200, 250, 300, 400 Hz; 4th order at 300 Hz) the largest stability margin on the full
  # plant at zeta_s = 0.008 that keeps the design modes near their target in the full loop
  # (ext1 gives way most: 0.042 for 0.05), and the second-smallest growth of the paper's
  # 13-mode controller at zeta_s = 0.
  anti_alias: butterworth:2:200
