# A job for amsipd run --config config/planar4_sim.yaml (docs/jobs.md): 0.3 m along the
# workpiece's underside from the scene path's start, at twice the path's speed.
#   amsipd job submit config/jobs/planar4-underside.yaml --wait
name: underside pass
speed_scale: 2.0
path:
  kind: polyline
  points_m:
    - [0.10, 1.40]
    - [0.40, 1.40]
  speed_m_s: 0.075
