# The paper's PA10 experiment (section 7, eq. 26; docs/spec.md section 4) with the hand's
# orientation held (issue 28): a tool 0.10 m along the hand's z axis (the TCP on the line), held
# pointing out over the box (-x of the base) and 30 deg up: rpy (0, -60, 0), its z axis
# (-0.866, 0, 0.5). Task pose: 6 rows, 1 DoF of self-motion left.
#
# Why this one: pointing straight down is out of reach (the wrist, 0.07 m above the hand, would
# be 0.97 m from the shoulder at the line's ends; the arm reaches 0.93 m), and pointing out
# with no tool leaves the elbow too low at the ends (S < 0 there: the forearm in the box's
# bands). The tool and the outward lean bring the wrist 0.15 m nearer the shoulder, so the
# elbow can rise over the box.
#
# Where the margins are (python bench/scene_margins.py --scene paper-pa10-pose --keep 0; a
# chain of shapes held on the pose at 41 points of the line, found by a beam search that keeps
# every joint 10 deg from its limits): smallest joint-limit margin 10.0 deg (W2, at the line's
# end), smallest S 0.268 (at the end; E of the pose task's self-motion, U 0), specified points
# and the chain through the joint origins at least 0.304 m from the box (at the start;
# clearance 0.30). Tracking alone (--beam 0) keeps 9.8 deg and S 0.270.
name: paper-pa10-pose
robot: pa10
tool: {xyz_m: [0.0, 0.0, 0.10], rpy_deg: [0.0, 0.0, 0.0]}
task: pose
object:
  boxes:
    - {min_m: [-0.95, -0.70, 0.00], max_m: [-0.45, 0.70, 0.30]}
potential:
  dh_m: 0.10
  v0: -10000
  v: [-10, -2, -1]
path:
  kind: line
  start_m: [-0.70, -0.50, 0.70]
  velocity_m_s: [0.0, 0.05, 0.0]
  duration_s: 20.0
  orientation: {rpy_deg: [0.0, -60.0, 0.0]}
preview_s: 2.0
control:
  # S is E (0.27-0.5 here) while no specified point is in a band, and one point in the outermost
  # band (v3 = -1) already makes it negative: keep the body out of all the bands (3 x 0.10 m)
  clearance_m: 0.30
# The optimizer block of paper-pa10.yaml (amsipd tune's trial 23, docs/tune.md), not the default
# GA: with the default block the GA's S came to 0.9876 of the global exploration's at the 5th
# percentile of the scan frames (amsipd simulate --scan-every 33, seed 1; the acceptance asks
# >= 0.99), where this block gave 0.9996 in a trial. Its 20 seeds from a 20,000-start
# exploration put the first population on the self-motion's best peak.
optimizer:
  population: 100
  elite: 7
  tournament: 2
  crossover_rate: 0.33
  blend_alpha: 0.43
  mutation_rate: 0.77
  mutation_sigma_rad: 0.0473
  mutation_sigma_large_rad: 1.04
  large_mutation_fraction: 0.12
  random_immigrants: 31
  actual_immigrant: false
  dls_iters: 4
  selector_min_S: 0.055
  seed_count: 20
  seed_starts: 20000
