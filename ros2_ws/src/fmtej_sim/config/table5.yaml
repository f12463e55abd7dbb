# The paper's section-5 arm (Table 5) for the plant and for the controller's model. Load it
# after fmtej_sim.yaml and fmtej_controller.yaml (later files win):
#   --ros-args --params-file .../fmtej_sim.yaml --params-file .../table5.yaml
# tests/test_launch.py checks these numbers against fmtej_sim.presets.
fmtej_plant:
  ros__parameters:
    preset: table5
fmtej_controller:
  ros__parameters:
    link_lengths_m: [0.5, 0.5]
    link_com_m: [0.25, 0.25]
    link_masses_kg: [0.5, 0.5]
    link_inertias_kgm2: [0.01, 0.01]
