"""A camera through OpenCV's ``cv2.VideoCapture``: a device index, a video file or a URL."""

from .camera import OpenCVCamera

__all__ = ["OpenCVCamera"]
