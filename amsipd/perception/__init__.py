"""Perception: from camera images to what the index needs.

- :mod:`.calibration`: pixel -> camera-plane metres (a homography, optional lens distortion),
  YAML files, calibration from a picture of a chessboard;
- :mod:`.extract`: the object's surface in an image, sub-pixel, as polylines in pixels and metres;
- :mod:`.objectmap`: what the camera has seen on the work plane, as the band-code grid of
  eqs. 9-10 and a signed distance field, rebuilt where it changed;
- :mod:`.render`: synthetic camera images with their ground truth (the simulated camera and the
  tests);
- :mod:`.accuracy`: distances between an extracted surface and the true one, in pixels;
- :mod:`.commands`: the bodies of ``amsipd surface`` and ``amsipd calibrate``.

A sibling of :mod:`amsipd.preview`: it imports :mod:`amsipd.core`, :mod:`amsipd.schema` and
:mod:`amsipd.errors` only (``pyproject.toml``, layers contract).
"""
