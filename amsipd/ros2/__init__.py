"""The daemon's ROS 2 topics over rmw_zenoh: the names amsipd gives them (:mod:`.topics`) and the
publisher on the daemon's Zenoh session (:mod:`.publisher`), on top of the wire form of
:mod:`ros2_zenoh`. The viewing stage (:mod:`amsipd.runtime.viewing`) feeds it."""
