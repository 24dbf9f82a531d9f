"""A minimal PDF reader for tests: page count and the text of every page, read from the file
by the PDF specification (objects, FlateDecode streams, Type0 fonts' ToUnicode CMaps, Tf / Tj /
TJ operators), independently of the library that wrote it. Enough for PDFs without object
streams or encryption (fpdf2's default output); not a general parser."""

from __future__ import annotations

import re
import zlib

_OBJ = re.compile(rb"(\d+) 0 obj(.*?)endobj", re.S)
_STREAM = re.compile(rb"stream\r?\n(.*?)\r?\nendstream", re.S)


def _objects(pdf: bytes) -> dict[int, tuple[bytes, bytes | None]]:
    """Object number -> (dictionary text, decoded stream or None)."""
    out: dict[int, tuple[bytes, bytes | None]] = {}
    for m in _OBJ.finditer(pdf):
        body = m.group(2)
        s = _STREAM.search(body)
        data = None
        if s:
            data = s.group(1)
            if b"/FlateDecode" in body[: s.start()]:
                data = zlib.decompress(data)
        out[int(m.group(1))] = (body if s is None else body[: s.start()], data)
    return out


def page_count(pdf: bytes) -> int:
    """Number of /Type /Page objects (not /Pages)."""
    return sum(1 for d, _ in _objects(pdf).values() if re.search(rb"/Type\s*/Page(?![s\w])", d))


def _cmap(data: bytes) -> dict[int, str]:
    m: dict[int, str] = {}
    for block in re.findall(rb"beginbfchar(.*?)endbfchar", data, re.S):
        for src, dst in re.findall(rb"<([0-9A-Fa-f]+)>\s*<([0-9A-Fa-f]+)>", block):
            m[int(src, 16)] = bytes.fromhex(dst.decode()).decode("utf-16-be")
    for block in re.findall(rb"beginbfrange(.*?)endbfrange", data, re.S):
        for lo, hi, dst in re.findall(
            rb"<([0-9A-Fa-f]+)>\s*<([0-9A-Fa-f]+)>\s*<([0-9A-Fa-f]+)>", block
        ):
            base = int(dst, 16)
            for i, code in enumerate(range(int(lo, 16), int(hi, 16) + 1)):
                m[code] = chr(base + i)
    return m


_ESC = {b"n": b"\n", b"r": b"\r", b"t": b"\t", b"b": b"\b", b"f": b"\f"}


def _literal(raw: bytes) -> bytes:
    """A PDF literal string's bytes (backslash escapes and octal codes resolved)."""
    return re.sub(
        rb"\\([0-7]{1,3}|.)",
        lambda m: (
            bytes([int(m.group(1), 8)])
            if m.group(1)[:1].isdigit()
            else _ESC.get(m.group(1), m.group(1))
        ),
        raw,
        flags=re.S,
    )


def _decode(data: bytes, cmap: dict[int, str] | None) -> str:
    if cmap is None:  # a simple font: one byte per character
        return data.decode("latin-1")
    codes = [int.from_bytes(data[i : i + 2], "big") for i in range(0, len(data) - 1, 2)]
    return "".join(cmap.get(x, "?") for x in codes)


def text(pdf: bytes) -> str:
    """The text shown on all pages, in content-stream order (strings joined by spaces)."""
    objs = _objects(pdf)
    font_cmap: dict[int, dict[int, str]] = {}
    for num, (d, _) in objs.items():
        tu = re.search(rb"/ToUnicode\s+(\d+) 0 R", d)
        if b"/Type /Font" in d and tu:
            data = objs[int(tu.group(1))][1] or b""
            font_cmap[num] = _cmap(data)
    names: dict[bytes, int] = {}
    for d, _ in objs.values():
        for name, ref in re.findall(rb"/(F\d+)\s+(\d+) 0 R", d):
            names[name] = int(ref)
    contents = {int(r) for d, _ in objs.values() for r in re.findall(rb"/Contents\s+(\d+) 0 R", d)}
    words: list[str] = []
    tok = re.compile(rb"/(F\d+)\s+[\d.]+\s+Tf|<([0-9A-Fa-f]*)>|\(((?:\\.|[^\\)])*)\)")
    for c in sorted(contents):
        cmap: dict[int, str] | None = None
        for m in tok.finditer(objs[c][1] or b""):
            if m.group(1):
                cmap = font_cmap.get(names.get(m.group(1), -1))
            elif m.group(2) is not None:
                words.append(_decode(bytes.fromhex(m.group(2).decode()), cmap))
            else:
                words.append(_decode(_literal(m.group(3)), cmap))
    return " ".join(words)
