# The paper's Table 1 validation blade (Traugott, Patil & Holzapfel; data from
# Hodges & Rutkowski 1981). Elastic axis and centre of gravity both at 50 % chord, so the
# mass-centre offset is zero.
#
# Not given in the paper (see the packaged tables, blade_model/data/paper_tables.json, "note"): extension and shear are
# treated as rigid (EA = GA2 = GA3 = 1e10 N, i.e. extension/shear frequencies far above
# the modes of interest), and the sectional rotary inertia for bending is negligible
# (I22 = I33 = 1e-6 kg m, 1e-5 of the torsional inertia).
name: table1-validation
span: 16.0                   # m (Table 1)
elements: 10                 # the paper's "present: 10 elem" column of Table 2
section:
  stiffness:
    EA: 1.0e10               # N (rigid, see above)
    GA2: 1.0e10              # N (rigid)
    GA3: 1.0e10              # N (rigid)
    GJ: 1.0e4                # N m^2 (Table 1: torsional rigidity)
    EI2: 2.0e4               # N m^2 (Table 1: flap bending rigidity)
    EI3: 4.0e6               # N m^2 (Table 1: chordwise bending rigidity)
  mass_per_length: 0.75      # kg/m (Table 1)
  mass_center_offset: [0.0, 0.0]   # m (CG and elastic axis both at 50 % chord)
  inertia: {I11: 0.1, I22: 1.0e-6, I33: 1.0e-6}   # kg m (Table 1: 0.1 about 50 % chord)
motion:
  angular_velocity: [0.0, 0.0, 0.0]   # rad/s; Table 2 also uses [0, 0, 3.189]
  root_velocity: [0.0, 0.0, 0.0]      # m/s; Table 2 also uses [0, 51.03, 0] (16 m hub offset)
