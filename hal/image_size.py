"""An image file's size from its header, before anything decodes it, so that a file which claims
40000 x 40000 pixels (1.6 gigapixels in a few hundred bytes) is refused instead of decoded.

:func:`read_header` sizes the formats a camera or a user gives us: PNG (IHDR), JPEG (the SOF
frame header), BMP, PBM/PGM/PPM and PFM, WebP (VP8, VP8L, VP8X) and TIFF (the first IFD, the
page OpenCV decodes). Everything else OpenCV could decode (JPEG 2000, OpenEXR, AVIF, GIF, HDR,
Sun raster, PAM) is refused: a format we cannot size before decoding is not decoded.
:func:`check_image_file` applies the limits (:data:`MAX_PIXELS`, :data:`MAX_FILE_BYTES`) to a
file and returns its bytes, read once.

Standard library only: the camera drivers (which import only the HAL) and amsipd's commands
use the same check.
"""

from __future__ import annotations

import os
import re
import struct
from typing import NamedTuple

MAX_PIXELS = 50_000_000  # 50 megapixels: 7 times a 4K frame; 50 MB as the grey image we decode
MAX_FILE_BYTES = 64 << 20  # 64 MiB
SIZED = "PNG, JPEG, BMP, PBM/PGM/PPM, PFM, WebP, TIFF"
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_PNM = re.compile(rb"\A(P[1-6]|P[fF])((?:\s+|#[^\n]*\n)+)(\d+)((?:\s+|#[^\n]*\n)+)(\d+)")


class ImageHeader(NamedTuple):
    format: str
    width: int
    height: int

    @property
    def pixels(self) -> int:
        return self.width * self.height


class ImageRefused(ValueError):
    """What is wrong with an image file, one line without the file's name (the caller adds it
    with the field it was given in)."""


def read_header(data: bytes) -> ImageHeader:
    """The format and size of the image whose file starts with ``data`` (the whole file for
    JPEG and TIFF, whose size may come late). Raises ImageRefused for a format that is not
    sized here or a header that is cut short or says nothing sensible."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        if len(data) < 24 or data[12:16] != b"IHDR":
            raise ImageRefused("PNG without its IHDR header")
        w, h = struct.unpack(">II", data[16:24])
        return _sized("PNG", w, h)
    if data[:2] == b"\xff\xd8":
        return _jpeg(data)
    if data[:2] == b"BM" and len(data) >= 26:
        (dib,) = struct.unpack("<I", data[14:18])
        w, h = struct.unpack("<HH", data[18:22]) if dib == 12 else struct.unpack("<ii", data[18:26])
        return _sized("BMP", w, abs(h))
    m = _PNM.match(data[:4096])
    if m:
        return _sized("PFM" if m.group(1) in (b"Pf", b"PF") else "PNM", int(m.group(3)), int(m.group(5)))
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return _webp(data)
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return _tiff(data)
    raise ImageRefused(f"not an image format sized before decoding (allowed: {SIZED})")


# what else cv2.imread and cv2.VideoCapture's image-sequence backend would decode
_UNSIZED_MAGIC = (b"\x00\x00\x00\x0cjP  \r\n\x87\n", b"\xffO\xffQ",  # JPEG 2000 (JP2, J2K)
                  b"v/1\x01", b"GIF87a", b"GIF89a", b"#?RADIANCE", b"#?RGBE",  # OpenEXR, GIF, HDR
                  b"\x59\xa6\x6a\x95", b"P7\n")  # Sun raster, PAM


def is_image(data: bytes) -> bool:
    """Whether ``data`` starts like an image file OpenCV decodes (sized here or not), as
    opposed to a video or anything else: what a camera driver checks before it opens a file."""
    if any(data.startswith(m) for m in _UNSIZED_MAGIC):
        return True
    if data[4:8] == b"ftyp" and data[8:12] in (b"avif", b"avis"):  # AVIF, not an MP4
        return True
    try:
        read_header(data)
    except ImageRefused as e:
        return not str(e).startswith("not an image format")
    return True


def _sized(fmt: str, w: int, h: int) -> ImageHeader:
    if w <= 0 or h <= 0:
        raise ImageRefused(f"{fmt} header says {w} x {h} px")
    return ImageHeader(fmt, int(w), int(h))


def _jpeg(data: bytes) -> ImageHeader:
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            raise ImageRefused("JPEG with a broken marker before its frame header")
        while i < n and data[i] == 0xFF:  # fill bytes
            i += 1
        if i >= n:
            break
        marker = data[i]
        i += 1
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # no length
            continue
        if marker in (0xD9, 0xDA):  # the end, or the scan, before any frame header
            raise ImageRefused("JPEG without a frame header (SOF) before its data")
        if i + 2 > n:
            break
        (length,) = struct.unpack(">H", data[i:i + 2])
        if marker in _JPEG_SOF:
            if i + 7 > n:
                break
            h, w = struct.unpack(">HH", data[i + 3:i + 7])
            if h == 0:
                raise ImageRefused("JPEG whose height comes after the data (DNL): not sized")
            return _sized("JPEG", w, h)
        if length < 2:
            raise ImageRefused(f"JPEG segment of length {length}")
        i += length
    raise ImageRefused("JPEG cut short before its frame header (SOF)")


def _webp(data: bytes) -> ImageHeader:
    chunk, body = data[12:16], data[20:]
    if chunk == b"VP8 " and len(body) >= 10 and body[3:6] == b"\x9d\x01\x2a":
        w, h = struct.unpack("<HH", body[6:10])
        return _sized("WebP", w & 0x3FFF, h & 0x3FFF)
    if chunk == b"VP8L" and len(body) >= 5 and body[0] == 0x2F:
        (bits,) = struct.unpack("<I", body[1:5])
        return _sized("WebP", (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1)
    if chunk == b"VP8X" and len(body) >= 10:
        w = int.from_bytes(body[4:7], "little") + 1
        h = int.from_bytes(body[7:10], "little") + 1
        return _sized("WebP", w, h)
    raise ImageRefused("WebP without a VP8, VP8L or VP8X header")


def _tiff(data: bytes) -> ImageHeader:
    e = "<" if data[:2] == b"II" else ">"
    try:
        (ifd,) = struct.unpack(e + "I", data[4:8])
        (count,) = struct.unpack(e + "H", data[ifd:ifd + 2])
        size = {}
        for k in range(count):
            tag, typ, _, value = struct.unpack(e + "HHI4s", data[ifd + 2 + 12 * k:ifd + 14 + 12 * k])
            if tag in (256, 257) and typ in (3, 4):
                size[tag] = struct.unpack(e + ("H" if typ == 3 else "I"), value[:2 if typ == 3 else 4])[0]
    except struct.error:
        raise ImageRefused("TIFF cut short in its first directory") from None
    if 256 not in size or 257 not in size:
        raise ImageRefused("TIFF without ImageWidth and ImageLength in its first directory")
    return _sized("TIFF", size[256], size[257])


def size_problem(header: ImageHeader, max_pixels: int = MAX_PIXELS) -> str | None:
    """Why an image of this size is refused (one line naming the limit), or None."""
    if header.pixels <= max_pixels:
        return None
    return (f"{header.format} of {header.width} x {header.height} px ({header.pixels / 1e6:.1f} "
            f"megapixels) is above the limit of {max_pixels / 1e6:g} megapixels (allowed: at most "
            f"{max_pixels} pixels)")


def check_image_file(path, max_pixels: int = MAX_PIXELS,
                     max_bytes: int = MAX_FILE_BYTES) -> tuple[bytes, ImageHeader]:
    """The bytes of the image file ``path`` (read once) and its header, when it is at most
    ``max_bytes`` long, of a format sized here, and of at most ``max_pixels``. Raises
    ImageRefused saying which limit (OSError when the file cannot be read)."""
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size > max_bytes:
            raise ImageRefused(f"{size} bytes is above the limit of {max_bytes >> 20} MiB "
                               f"(allowed: at most {max_bytes} bytes)")
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:  # it grew while we read
        raise ImageRefused(f"more than {max_bytes} bytes (allowed: at most {max_bytes} bytes)")
    if not data:
        raise ImageRefused("the file is empty")
    header = read_header(data)
    problem = size_problem(header, max_pixels)
    if problem:
        raise ImageRefused(problem)
    return data, header
