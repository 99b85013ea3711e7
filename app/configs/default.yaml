# The default run of rtff: `make run` and `rtff run` load this file.
# Every key of the config tree can be changed here, in a copy passed with --config FILE, or on
# the command line with --set key=value (`rtff config show` prints the whole resolved tree).
# Units are SI: metres, seconds, newtons, radians (angles named *_deg are degrees).

control_rate_hz: 20.0        # the tree's tick rate (the method's 20 Hz); control periods follow
estimator_rate_hz: 10.0      # the fabric-state estimator's rate

cell:
  type: sim                  # the simulated dual-arm fabric table
  fabric: default            # a material preset or a YAML file

panel:
  template: null             # CAD outline (.dxf/.json, AAMA/ASTM pattern); null: the T-shirt panel
  scale: 1.0
  piece: null                # a pattern file's piece (needed where it holds several)
  size: null                 # the piece's size (needed where it comes in several)
  unfold: true               # a piece cut on the fold: mirror it into the whole panel
  units: null                # units of an outline file that states none (m, cm, mm, in, ft)

task:
  targets: []                # [{x: m, y: m, yaw_deg: deg}, ...] in turn; []: one random target
  seed: 0                    # wrinkled start, random target and every noise source
  orientation_deg: 0.0       # neckline orientation of the wrinkled start
  timeout_s: 180.0           # time allowed for each target
  target_margin_m: 0.02      # targets keep the panel this far inside the camera's view

estimator:
  type: learned              # learned (camera frames) | oracle (the simulator's true mesh)
  checkpoint: null           # MeshGAT .safetensors; null: the shipped perception/checkpoints/gat_default

coarse:
  type: expert               # the scripted expert

tree:
  visual_servo: true         # false: the "w/o VS" ablation (coarse policy only)
  thresholds:
    flatness: {enter: 0.95, leave: 0.93, above: true}        # Φ of the handoff (ε_Φ)
    flatness_leave_estimates: 1         # fresh estimates in a row below 0.93 that end "flat"
    alignment_m: {enter: 0.05, leave: 0.06, above: false}    # ‖ē‖ of the handoff (ε_ē)
    grasp_force_n: {enter: 2.5, leave: 2.0, above: true}     # F_z of servoing (F_z^g)
    convergence: {hold_estimates: 5}    # Done: K consecutive fresh estimates within 5 mm, 0.5°
  handoff: {max_attempts: 3, max_total_s: 30.0}  # bounded grasp attempts, then 10 s of coarse
  servo_max_occlusion: null  # e.g. 0.4: servoing holds while the pads hide more of the panel
  placement: {check: true, max_retakes: 1}  # Done checks the panel with the pads home (method: false)

recording:
  path: runs/episode_seed{seed}.rrd   # rerun recording; {seed} is the task's seed; null: none
  viewer: null   # also stream live: spawn (start a viewer) or a rerun+http:// URL to connect to
