"""Text that crosses a trust boundary on its way into a log line: what a client, a peer, a bus or
a file sent (:func:`foreign`), and every log record at the end (:class:`OneLineFormatter`).

A log line is read by people and by journald, both of which take a newline for the start of a
new record: text that came from outside must never start one, nor move a terminal's cursor, nor
hide what follows. So every control character (C0, DEL, C1, the Unicode line and paragraph
separators, bidirectional and other format characters, surrogates, private and unassigned code
points) is written as a Python-style escape (``\\n``, ``\\x1b``, ``\\u2028``), and foreign text
is also cut to a bounded length.

Standard library only, in the HAL so that drivers (which import nothing of amsipd's) put what a
device or a file sent into their messages the same way the daemon does.
"""

from __future__ import annotations

import logging
import os
import sys
import unicodedata

FOREIGN_LIMIT = 200  # characters of foreign text kept in one message (after escaping)
LINE_LIMIT = 4000  # characters of one log or error line (a config value quoted whole, say)
_UNSAFE = ("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp")
_SHORT = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape_char(c: str) -> str:
    if c in _SHORT:
        return _SHORT[c]
    o = ord(c)
    if 0xDC80 <= o <= 0xDCFF:  # a byte that was not UTF-8 (surrogateescape): the byte itself
        return f"\\x{o - 0xDC00:02x}"
    return f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}"


def _unsafe(c: str) -> bool:
    return not (" " <= c <= "~") and (c < " " or unicodedata.category(c) in _UNSAFE)


def escape(text: str) -> str:
    """``text`` with every control character escaped: one line, nothing a terminal acts on.
    Printable text (any script) is kept as it is; backslashes are kept (use :func:`foreign`
    for text whose escapes must be told apart from the sender's own backslashes)."""
    if text.isascii() and text.isprintable():
        return text
    return "".join(_escape_char(c) if _unsafe(c) else c for c in text)


def one_line(text: str, limit: int = LINE_LIMIT) -> str:
    """:func:`escape`, cut after ``limit`` characters with ``...(N chars)``: a line of ours
    that may quote something long."""
    text = escape(text)
    return text if len(text) <= limit else f"{text[:limit]}...({len(text)} chars)"


def foreign(value, limit: int = FOREIGN_LIMIT) -> str:
    """Text that came from outside (a client's message, a key or payload from the network, a
    bus frame, a file name, a configuration value) made fit for one log line: bytes decoded as
    UTF-8 (what is not UTF-8 as ``\\xNN``), anything else by ``str()``; backslashes doubled and
    control characters escaped (so the result reads back unambiguously); cut after ``limit``
    characters with ``...(N chars)`` saying how long it was. Never raises; the result has no
    control character and at most ``limit + 32`` characters."""
    try:
        if isinstance(value, (bytes, bytearray, memoryview)):
            text = bytes(value).decode("utf-8", "surrogateescape")
        else:
            text = value if isinstance(value, str) else str(value)
    except Exception as e:  # a __str__ that raises: say so, it is still one line
        text = f"<unprintable {type(value).__name__}: {type(e).__name__}>"
    limit = max(0, int(limit))
    out: list[str] = []
    used = 0
    for c in text:
        piece = "\\\\" if c == "\\" else _escape_char(c) if _unsafe(c) else c
        if used + len(piece) > limit:
            out.append(f"...({len(text)} chars)")
            break
        out.append(piece)
        used += len(piece)
    return "".join(out)


class OneLineFormatter(logging.Formatter):
    """A :class:`logging.Formatter` whose every line is one record: the formatted message
    (arguments included, whatever they carry) has its control characters escaped and is cut
    after :data:`LINE_LIMIT` characters (:func:`one_line`); a traceback
    or stack, multi-line by nature, follows on lines of its own that start with ``  | `` (and
    are escaped too), so that none of them can pass for a record of its own."""

    def formatMessage(self, record: logging.LogRecord) -> str:
        return one_line(super().formatMessage(record))

    def formatException(self, ei) -> str:
        return _continued(super().formatException(ei))

    def formatStack(self, stack_info: str) -> str:
        return _continued(super().formatStack(stack_info))


def _continued(text: str) -> str:
    return "\n".join("  | " + escape(line) for line in text.splitlines())


def log_to_stderr(level: str | int = "INFO", fmt: str | None = None) -> logging.Handler | None:
    """What :func:`logging.basicConfig` does, with :class:`OneLineFormatter`: when the root
    logger has no handler yet, one to stderr at ``level``, one line per record, ``TIME LEVEL
    NAME: MESSAGE`` (without the time under journald, which stamps lines itself) or ``fmt``.
    Returns the handler, or None when the root had one already (a test's, a second call's)."""
    root = logging.getLogger()
    if root.handlers:
        return None
    if fmt is None:
        fmt = "%(levelname)s %(name)s: %(message)s" if os.environ.get("JOURNAL_STREAM") else \
            "%(asctime)s %(levelname)s %(name)s: %(message)s"
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(OneLineFormatter(fmt))
    root.addHandler(handler)
    root.setLevel(level if isinstance(level, int) else
                  getattr(logging, str(level).upper(), logging.INFO))
    return handler
