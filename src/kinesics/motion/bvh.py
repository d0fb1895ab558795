"""BVH (Biovision Hierarchy) reading and writing, faithful to the file's channel layout.

Reading keeps everything a BVH file says: joint names and hierarchy, OFFSETs, End Sites, the
per-joint channel list (any subset and order of the six channels, hence the rotation order),
translation channels on any joint, and Frame Time as a float (``Motion.fps = 1 / FrameTime``).
Writing reproduces the channel values of a file it read: rotations become Euler angles again
with :func:`kinesics.motion.quat.to_euler_continuous`, steered at frame 0 by the angles the file
held there (``Skeleton.euler_reference``) and continuous from frame to frame after that.

Translation channels
--------------------
For each joint with position channels the reader decides whether the channel values *replace*
the OFFSET (absolute) or are *added* to it (relative): absolute when the median channel value over
all frames lies within half the offset's length of the offset (an all-zero offset counts as
absolute), else relative. In the shared ReActIdle files the root is relative (OFFSET y = 0.72,
channel y ~ 0) and the non-root 6-channel joints are absolute (their values equal their OFFSET).
For a joint with only some position channels the rule looks at those components of the OFFSET
only; the other components always come from the OFFSET.
The choice is stored in ``Skeleton.position_absolute`` and the writer honours it. A file with no
frames gives no evidence: its root is taken as relative and other joints as absolute.

Frame count
-----------
Fewer frame rows than ``Frames:`` declares is an error (a truncated file). More rows than declared
is a :class:`BVHWarning`, and only the declared number of frames is read: the header is the
contract, and extra rows usually come from a tool that appended data without updating it.

Rotation channels
-----------------
Joints with one or two rotation channels are read exactly (the product of the axis rotations in
file order). On writing, a rotation that such a joint cannot represent (for example after
blending) is projected: the angles of a completed three-axis order are computed and the missing
axis is dropped. Joints without rotation channels are written without rotation, and joints
without position channels with their OFFSET: the file has no place for anything else.
"""

from __future__ import annotations

import io
import math
import os
import re
import warnings
from collections.abc import Iterator

import numpy as np

from kinesics.errors import BVHError
from kinesics.fileio import atomic_write
from kinesics.motion import quat
from kinesics.motion.motion import Motion
from kinesics.motion.skeleton import POSITION_CHANNELS, VALID_CHANNELS, Skeleton

__all__ = ["BVHWarning", "format_bvh", "parse_bvh", "read_bvh", "write_bvh"]

_AXIS = {"X": 0, "Y": 1, "Z": 2}
_FRAMES_RE = re.compile(r"\s*Frames\s*:\s*(\S*)\s*(\S*)")
#: Largest magnitude of any number in a BVH file (offsets in any length unit, positions,
#: angles in degrees): beyond it squares and sums of joints would overflow or lose all
#: precision, and no capture comes near it.
MAX_VALUE = 1e9
#: Frame Time range in seconds: 100,000 frames per second to one frame an hour.
FRAME_TIME_RANGE = (1e-5, 3600.0)
_FRAME_TIME_RE = re.compile(r"\s*Frame\s+Time\s*:\s*(\S*)\s*(\S*)")


class BVHWarning(UserWarning):
    """Something in a BVH file was unusual but could be read (e.g. more rows than declared)."""


# ---------------------------------------------------------------------------------------------
# low-level text helpers
# ---------------------------------------------------------------------------------------------
def _lines(text: str, pos: int, lineno: int) -> Iterator[tuple[str, int, int]]:
    """Yield ``(line, line number, offset after the line)`` lazily from ``pos``."""
    n = len(text)
    while pos < n:
        nl = text.find("\n", pos)
        end = n if nl < 0 else nl
        yield text[pos:end], lineno, (n if nl < 0 else nl + 1)
        pos = n if nl < 0 else nl + 1
        lineno += 1


def _float(tok: str, what: str, path: str, line: int) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise BVHError(f"{what}: expected a number, found {tok!r}", path, line) from None
    if not math.isfinite(v):
        raise BVHError(f"{what}: expected a finite number, found {tok!r}", path, line)
    if abs(v) > MAX_VALUE:
        raise BVHError(f"{what}: expected a number of magnitude at most {MAX_VALUE:g}, found "
                       f"{tok!r}", path, line)
    return v


class _Joint:
    __slots__ = ("name", "parent", "offset", "channels", "line", "end_sites")

    def __init__(self, name: str, parent: int, line: int):
        self.name = name
        self.parent = parent
        self.offset: tuple[float, float, float] | None = None
        self.channels: tuple[str, ...] | None = None
        self.line = line
        self.end_sites: list[tuple[float, float, float]] = []


# ---------------------------------------------------------------------------------------------
# hierarchy
# ---------------------------------------------------------------------------------------------
_EXPECTED = "ROOT, JOINT, End Site, OFFSET, CHANNELS, '{', '}' or MOTION"


def _parse_hierarchy(text: str, path: str) -> tuple[list[_Joint], int, int]:
    """Parse from the start of ``text`` up to and including the MOTION line.

    Line based: a keyword starts a line and takes the rest of it (a trailing ``{`` after
    ``JOINT name`` or ``End Site`` is accepted, and braces may share a line).

    Returns
    -------
    joints : list of _Joint
        In file (depth-first) order.
    pos : int
        Offset in ``text`` just after the MOTION line.
    lineno : int
        Line number of the line after MOTION.
    """
    joints: list[_Joint] = []
    index: dict[str, int] = {}
    stack: list[int] = []  # open blocks: joint index, or -1 for an End Site
    es_offset: tuple[float, float, float] | None = None
    es_line = 0
    brace_for: str | None = None  # what the next '{' opens ("joint" / "end"), if one is due
    brace_line = 0
    seen_hierarchy = False
    root_done = False
    last_ln = 1

    def open_name() -> str:
        j = next((s for s in reversed(stack) if s >= 0), None)
        return "" if j is None else f" (joint {joints[j].name!r} opened at line {joints[j].line})"

    for line, ln, after in _lines(text, 0, 1):
        toks = line.split()
        if not toks:
            continue
        last_ln = ln
        if not seen_hierarchy:
            if toks[0] != "HIERARCHY":
                if toks[0] == "MOTION":
                    raise BVHError("missing HIERARCHY section: the file starts with MOTION",
                                   path, ln)
                raise BVHError(f"missing HIERARCHY: expected the keyword HIERARCHY, found "
                               f"{toks[0]!r}", path, ln)
            if len(toks) > 1:
                raise BVHError(f"unexpected {toks[1]!r} after HIERARCHY", path, ln)
            seen_hierarchy = True
            continue
        i = 0
        while i < len(toks):
            tok = toks[i]
            if brace_for is not None and tok != "{":
                raise BVHError(f"expected '{{' to open the block started at line {brace_line}, "
                               f"found {tok!r}", path, ln)
            if tok == "{":
                if brace_for is None:
                    raise BVHError("unexpected '{' (a brace must follow ROOT, JOINT or End Site)",
                                   path, ln)
                stack.append(len(joints) - 1 if brace_for == "joint" else -1)
                brace_for = None
                i += 1
                continue
            if tok == "}":
                if not stack:
                    raise BVHError("unbalanced braces: '}' closes nothing", path, ln)
                top = stack.pop()
                if top < 0:
                    if es_offset is None:
                        raise BVHError(f"missing OFFSET in the End Site opened at line {es_line}",
                                       path, ln)
                    joints[stack[-1]].end_sites.append(es_offset)
                else:
                    jt = joints[top]
                    if jt.offset is None:
                        raise BVHError(f"missing OFFSET for joint {jt.name!r} (opened at line "
                                       f"{jt.line})", path, ln)
                    if jt.channels is None:
                        jt.channels = ()
                    root_done = root_done or not stack
                i += 1
                continue
            rest = toks[i + 1:]
            if tok in ("ROOT", "JOINT"):
                if tok == "ROOT" and root_done:
                    raise BVHError("a second ROOT: files with more than one root are not "
                                   "supported", path, ln)
                if tok == "ROOT" and stack:
                    raise BVHError("ROOT inside another joint (unbalanced braces?)", path, ln)
                if tok == "JOINT" and not stack:
                    raise BVHError("JOINT outside the ROOT's braces (unbalanced braces?)" if
                                   root_done else "JOINT before ROOT", path, ln)
                if stack and stack[-1] < 0:
                    raise BVHError("JOINT inside an End Site", path, ln)
                words = rest
                trailing = bool(words) and words[-1] == "{"
                if trailing:
                    words = words[:-1]
                if not words:
                    raise BVHError(f"{tok} without a name", path, ln)
                name = " ".join(words)
                if name in index:
                    raise BVHError(f"duplicate joint name {name!r} (first defined at line "
                                   f"{joints[index[name]].line}); joint names must be unique",
                                   path, ln)
                index[name] = len(joints)
                joints.append(_Joint(name, stack[-1] if stack else -1, ln))
                brace_for, brace_line = "joint", ln
                if trailing:
                    stack.append(len(joints) - 1)
                    brace_for = None
                break
            if tok == "End":
                if not rest or rest[0].lower() != "site":
                    raise BVHError("expected 'End Site'", path, ln)
                if not stack or stack[-1] < 0:
                    raise BVHError("End Site outside a joint", path, ln)
                if rest[1:] not in ([], ["{"]):
                    raise BVHError(f"unexpected {' '.join(rest[1:])!r} after End Site", path, ln)
                es_offset, es_line = None, ln
                if rest[1:]:
                    stack.append(-1)
                else:
                    brace_for, brace_line = "end", ln
                break
            if tok == "OFFSET":
                if not stack:
                    raise BVHError("OFFSET outside any joint", path, ln)
                if len(rest) < 3:
                    raise BVHError(f"OFFSET needs 3 numbers, found {len(rest)}", path, ln)
                off = tuple(_float(v, "OFFSET", path, ln) for v in rest[:3])
                if stack[-1] < 0:
                    if es_offset is not None:
                        raise BVHError("second OFFSET in one End Site", path, ln)
                    es_offset = off  # type: ignore[assignment]
                else:
                    jt = joints[stack[-1]]
                    if jt.offset is not None:
                        raise BVHError(f"second OFFSET for joint {jt.name!r}", path, ln)
                    jt.offset = off  # type: ignore[assignment]
                i += 4
                continue
            if tok == "CHANNELS":
                if not stack:
                    raise BVHError("CHANNELS outside any joint", path, ln)
                if stack[-1] < 0:
                    raise BVHError("an End Site cannot have CHANNELS", path, ln)
                jt = joints[stack[-1]]
                if jt.channels is not None:
                    raise BVHError(f"second CHANNELS line for joint {jt.name!r}", path, ln)
                if not rest:
                    raise BVHError("CHANNELS needs a count and channel names", path, ln)
                try:
                    count = int(rest[0])
                except ValueError:
                    raise BVHError(f"CHANNELS: expected a channel count, found {rest[0]!r}",
                                   path, ln) from None
                names = [w for w in rest[1:] if w != "}"]
                n_close = len(rest) - 1 - len(names)
                if n_close and rest[-n_close:] != ["}"] * n_close:
                    raise BVHError("unexpected '}' inside a CHANNELS list", path, ln)
                if not 0 <= count <= 6:
                    raise BVHError(f"CHANNELS: a joint has 0 to 6 channels, found a count of "
                                   f"{count} for joint {jt.name!r}", path, ln)
                if count != len(names):
                    raise BVHError(
                        f"CHANNELS says {count} channels but lists {len(names)} "
                        f"({' '.join(names) or 'none'}) for joint {jt.name!r}", path, ln)
                canonical = {c.lower(): c for c in VALID_CHANNELS}
                for k, c in enumerate(names):
                    if c.lower() not in canonical:
                        raise BVHError(f"unknown channel name {c!r} for joint {jt.name!r}: "
                                       f"expected one of {', '.join(VALID_CHANNELS)}", path, ln)
                    names[k] = canonical[c.lower()]  # some exporters write "ZPosition"
                if len(set(names)) != len(names):
                    raise BVHError(f"repeated channel in {' '.join(names)} for joint "
                                   f"{jt.name!r}", path, ln)
                jt.channels = tuple(names)
                i += 2 + len(names)
                continue
            if tok == "MOTION":
                if stack or brace_for is not None:
                    raise BVHError(f"unbalanced braces: MOTION reached with "
                                   f"{len(stack) + (brace_for is not None)} block(s) not "
                                   f"closed{open_name()}", path, ln)
                if not joints:
                    raise BVHError("the HIERARCHY defines no ROOT joint", path, ln)
                if rest:
                    raise BVHError(f"unexpected {rest[0]!r} after MOTION", path, ln)
                return joints, after, ln + 1
            if tok == "HIERARCHY":
                raise BVHError("a second HIERARCHY keyword", path, ln)
            raise BVHError(f"unexpected {tok!r}: expected {_EXPECTED}", path, ln)
    if not seen_hierarchy:
        raise BVHError("empty file: expected a BVH file starting with HIERARCHY", path, 1)
    if stack or brace_for is not None:
        raise BVHError(f"unexpected end of file: {len(stack) + (brace_for is not None)} "
                       f"block(s) not closed{open_name()} (unbalanced braces), and no MOTION "
                       "section", path, last_ln)
    raise BVHError("missing MOTION section: the file ends after the HIERARCHY", path, last_ln)


def _next_nonblank(text: str, pos: int, lineno: int) -> tuple[str | None, int, int]:
    for line, ln, after in _lines(text, pos, lineno):
        if line.strip():
            return line, ln, after
        pos, lineno = after, ln + 1
    return None, lineno, len(text)


def _parse_motion_header(text: str, pos: int, lineno: int,
                         path: str) -> tuple[int, float, int, int, int]:
    """Parse ``Frames:`` and ``Frame Time:``; returns frames, frame time, data offset, data line,
    and the line of ``Frames:``."""
    line, ln, after = _next_nonblank(text, pos, lineno)
    if line is None:
        raise BVHError("unexpected end of file after MOTION: expected 'Frames: N'", path, ln)
    m = _FRAMES_RE.match(line)
    if not m:
        raise BVHError(f"expected 'Frames: N' after MOTION, found {line.strip()!r}", path, ln)
    if m.group(2):
        raise BVHError(f"unexpected text after the frame count: {line.strip()!r}", path, ln)
    try:
        n_frames = int(m.group(1))
    except ValueError:
        raise BVHError(f"Frames: expected a whole number, found {m.group(1)!r}", path,
                       ln) from None
    if n_frames < 0:
        raise BVHError(f"Frames: expected a number >= 0, found {n_frames}", path, ln)
    frames_line = ln
    line, ln, after = _next_nonblank(text, after, ln + 1)
    if line is None:
        raise BVHError("unexpected end of file: expected 'Frame Time: T' after 'Frames:'",
                       path, ln)
    m = _FRAME_TIME_RE.match(line)
    if not m:
        raise BVHError(f"expected 'Frame Time: T' (seconds per frame), found "
                       f"{line.strip()!r}", path, ln)
    if m.group(2):
        raise BVHError(f"unexpected text after the frame time: {line.strip()!r}", path, ln)
    ft = _float(m.group(1), "Frame Time", path, ln)
    lo, hi = FRAME_TIME_RANGE
    if not lo <= ft <= hi:
        raise BVHError(f"Frame Time: expected seconds per frame from {lo:g} to {hi:g} (100,000 "
                       f"frames per second to one frame an hour), found {m.group(1)}", path, ln)
    return n_frames, ft, after, ln + 1, frames_line


def _read_rows_slowly(block: str, first_line: int, n_channels: int, n_frames: int,
                      frames_line: int, path: str) -> tuple[np.ndarray, int, int]:
    """Row by row: the first ``n_frames`` rows, or a precise :class:`BVHError` at the first bad one.

    Returns the rows, the number of extra non-blank lines after them (not checked) and the line
    number of the first extra one.
    """
    rows: list[list[float]] = []
    last_ln = first_line - 1  # the Frame Time line, until a row is seen
    lines = _lines(block, 0, first_line)
    for line, ln, after in lines:
        toks = line.split()
        if not toks:
            continue
        last_ln = ln
        if len(rows) == n_frames:
            extra = 1 + sum(1 for rest, _, _ in lines if rest.strip())
            return np.array(rows, dtype=float).reshape(-1, n_channels), extra, ln
        if len(toks) != n_channels:
            if len(toks) < n_channels and not block[after:].strip():
                raise BVHError(
                    f"file is truncated: the last frame row has {len(toks)} of {n_channels} "
                    f"values, after {len(rows)} complete frames of the {n_frames} declared by "
                    f"'Frames:' (line {frames_line}); the file was cut short, re-export it",
                    path, ln)
            raise BVHError(f"frame row has {len(toks)} values, expected {n_channels} (the sum "
                           "of the CHANNELS counts)", path, ln)
        vals = []
        for k, t in enumerate(toks):
            try:
                v = float(t)
            except ValueError:
                raise BVHError(f"value {k + 1} of the frame row: expected a number, found "
                               f"{t!r}", path, ln) from None
            if not math.isfinite(v):
                raise BVHError(f"value {k + 1} of the frame row: expected a finite number, "
                               f"found {t!r}", path, ln)
            if abs(v) > MAX_VALUE:
                raise BVHError(f"value {k + 1} of the frame row: expected a number of "
                               f"magnitude at most {MAX_VALUE:g}, found {t!r}", path, ln)
            vals.append(v)
        rows.append(vals)
    if len(rows) < n_frames:
        raise BVHError(f"file is truncated: found {len(rows)} frame rows, expected {n_frames} "
                       f"(declared by 'Frames:' at line {frames_line}); the file was cut short, "
                       "re-export it or correct 'Frames:'", path, last_ln)
    return np.array(rows, dtype=float).reshape(-1, n_channels), 0, 0


def _read_frames(text: str, pos: int, first_line: int, n_channels: int, n_frames: int,
                 frames_line: int, path: str) -> np.ndarray:
    """The frame rows as an ``(n_frames, n_channels)`` array.

    Fast path: the whole numeric block in one vectorised pass (``numpy.loadtxt``'s C parser);
    only when that fails or finds something wrong are the rows walked one by one to report the
    offending line.
    """
    block = text[pos:]
    data: np.ndarray | None = None
    if block.strip():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                data = np.loadtxt(io.StringIO(block), dtype=np.float64, comments=None,
                                  ndmin=2)
        except ValueError:
            data = None
        if data is not None and (data.shape[1] != n_channels or data.shape[0] < n_frames
                                 or not np.all(np.abs(data[:n_frames]) <= MAX_VALUE)):
            data = None  # (NaN fails the comparison too)
    elif n_frames == 0:
        data = np.zeros((0, n_channels))
    if data is not None:
        extra = data.shape[0] - n_frames
        extra_line = _line_of_row(block, first_line, n_frames) if extra else 0
        data = data[:n_frames]
    else:
        data, extra, extra_line = _read_rows_slowly(block, first_line, n_channels, n_frames,
                                                    frames_line, path)
    if extra:
        warnings.warn(
            f"{path}:{extra_line}: {extra} frame row(s) more than the {n_frames} declared by "
            f"'Frames:' (line {frames_line}); reading {n_frames} frames and ignoring the rest",
            BVHWarning, stacklevel=4)
    return data


def _line_of_row(block: str, first_line: int, row: int) -> int:
    k = 0
    for line, ln, _ in _lines(block, 0, first_line):
        if line.strip():
            if k == row:
                return ln
            k += 1
    return first_line  # pragma: no cover


# ---------------------------------------------------------------------------------------------
# channels <-> poses
# ---------------------------------------------------------------------------------------------
def _complete_order(axes: str) -> str:
    """A three-axis Tait-Bryan order starting with ``axes`` (1 or 2 distinct letters)."""
    rest = [a for a in "XYZ" if a not in axes]
    return axes + "".join(rest)[: 3 - len(axes)]


def _channel_layout(channels: tuple[str, ...]) -> tuple[list[tuple[int, int]], str, list[int]]:
    """Position (axis, channel index) pairs, rotation order letters, rotation channel indices."""
    pos = [(_AXIS[c[0]], k) for k, c in enumerate(channels) if c in POSITION_CHANNELS]
    rot = [(c[0], k) for k, c in enumerate(channels) if c not in POSITION_CHANNELS]
    return pos, "".join(a for a, _ in rot), [k for _, k in rot]


def _build_motion(joints: list[_Joint], data: np.ndarray, frame_time: float) -> Motion:
    J = len(joints)
    F = data.shape[0]
    offsets = np.array([jt.offset for jt in joints], dtype=float)
    starts = np.cumsum([0] + [len(jt.channels or ()) for jt in joints])
    trans = np.broadcast_to(offsets, (F, J, 3)).copy()
    rots = np.empty((F, J, 4))
    rots[...] = (1.0, 0.0, 0.0, 0.0)
    absolute = [True] * J
    angles = np.zeros((F, J, 3))  # the rotation channel values of every frame, radians
    groups: dict[str, list[int]] = {}
    for j, jt in enumerate(joints):
        pos, order, rcols = _channel_layout(jt.channels or ())
        s = starts[j]
        if pos:
            axes = [a for a, _ in pos]
            vals = data[:, [s + k for _, k in pos]]
            off = offsets[j, axes]
            length = float(np.linalg.norm(off))  # of the animated components
            if F == 0:
                absolute[j] = length == 0 or j != 0
            else:
                med = np.median(vals, axis=0)
                absolute[j] = length == 0 or float(np.linalg.norm(med - off)) <= 0.5 * length
            trans[:, j, axes] = vals if absolute[j] else off + vals
        if len(order) == 3:
            groups.setdefault(order, []).append(j)
        elif order:
            ang = np.deg2rad(data[:, [s + k for k in rcols]])
            q = quat.axis_quat(order[0], ang[:, 0])
            for i in range(1, len(order)):
                q = quat.mul(q, quat.axis_quat(order[i], ang[:, i]))
            rots[:, j] = q
            angles[:, j, : len(order)] = ang
    for order, js in groups.items():
        cols = np.array([[starts[j] + k for k in _channel_layout(joints[j].channels)[2]]
                         for j in js])
        ang = np.deg2rad(data[:, cols])  # (F, Jg, 3)
        rots[:, js] = quat.from_euler(ang, order)
        angles[:, js] = ang
    es_par = [j for j, jt in enumerate(joints) for _ in jt.end_sites]
    es_off = [o for jt in joints for o in jt.end_sites]
    skel = Skeleton(
        names=tuple(jt.name for jt in joints),
        parents=np.array([jt.parent for jt in joints], dtype=np.int64),
        offsets=offsets,
        channels=tuple(jt.channels or () for jt in joints),
        end_site_parents=np.array(es_par, dtype=np.int64),
        end_site_offsets=np.array(es_off, dtype=float).reshape(-1, 3),
        position_absolute=tuple(absolute),
        euler_reference=angles[0] if F else None,
    )
    return Motion(skel, trans, rots, 1.0 / frame_time, angles)


# ---------------------------------------------------------------------------------------------
# public reading API
# ---------------------------------------------------------------------------------------------
def parse_bvh(text: str, path: str = "<string>") -> Motion:
    """Parse BVH text into a :class:`Motion`.

    Parameters
    ----------
    text : str
        The whole file. CRLF or CR line ends, tabs, blank lines and trailing spaces are fine.
    path : str
        Name used in error messages (``path:line: message``).

    Returns
    -------
    Motion
        ``fps = 1 / Frame Time``; the skeleton keeps the channel layout, End Sites, the per-joint
        translation mode (``position_absolute``) and frame 0's Euler angles
        (``euler_reference``, radians) so that :func:`format_bvh` reproduces the file.

    Raises
    ------
    BVHError
        With ``path:line`` and what was expected and found, for any malformed input.

    Warns
    -----
    BVHWarning
        When there are more frame rows than ``Frames:`` declares (the extra rows are ignored).
    """
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    if text.startswith("\ufeff"):
        text = text[1:]
    if not text.strip():
        raise BVHError("empty file: expected a BVH file starting with HIERARCHY", path, 1)
    joints, pos, lineno = _parse_hierarchy(text, path)
    n_channels = sum(len(jt.channels or ()) for jt in joints)
    n_frames, ft, dpos, dline, fline = _parse_motion_header(text, pos, lineno, path)
    if n_channels == 0:
        raise BVHError("the hierarchy declares no CHANNELS: there is nothing to animate",
                       path, joints[0].line)
    data = _read_frames(text, dpos, dline, n_channels, n_frames, fline, path)
    return _build_motion(joints, data, ft)


def read_bvh(path: str | os.PathLike) -> Motion:
    """Read a BVH file; see :func:`parse_bvh`.

    Raises
    ------
    BVHError
        If the file is missing, unreadable, not text, or malformed.
    """
    from kinesics.fileio import input_problem

    p = os.fspath(path)
    problem = input_problem(p)
    if problem is not None:
        raise BVHError(f"{problem}; expected a BVH motion file", p or "''")
    try:
        with open(p, encoding="utf-8", errors="strict", newline="") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise BVHError("no such file", p) from None
    except UnicodeDecodeError:
        try:
            with open(p, encoding="latin-1", newline="") as fh:
                text = fh.read()
        except OSError as exc:  # pragma: no cover
            raise BVHError(f"cannot read: {exc.strerror or exc}", p) from None
    except OSError as exc:
        raise BVHError(f"cannot read: {exc.strerror or exc}", p) from None
    if "\x00" in text[:4096]:
        raise BVHError("this is a binary file, not BVH text", p)
    return parse_bvh(text, p)


# ---------------------------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------------------------
def _frame_time_text(fps: float) -> str:
    """The shortest decimal frame time ``s`` with ``1 / float(s) == fps``.

    Such a decimal exists for most rates (for any rate read from a file, whose own Frame Time
    text is then found again); where none does (e.g. 29.97) the float nearest to ``1 / fps`` is
    written, whose reciprocal is within one unit in the last place of ``fps``.
    """
    ft = 1.0 / fps
    for digits in range(1, 18):
        s = np.format_float_positional(ft, precision=digits, unique=False, fractional=False,
                                       trim="-")
        if 1.0 / float(s) == fps:
            return s
    return np.format_float_positional(ft, unique=True, trim="-")


def _partial_euler(q: np.ndarray, axes: str, ref: np.ndarray | None) -> np.ndarray:
    """Angles ``(F, k)`` in radians of a joint with ``k < 3`` rotation channels ``axes``.

    The rotation is decomposed in a completed three-axis order, choosing per frame the Euler
    branch whose dropped angles are nearest zero (exactly zero when the rotation is one the
    channels can express); the kept angles are then unwrapped to be continuous over time and
    frame 0 is moved by whole turns to be nearest ``ref``.
    """
    k = len(axes)
    e0 = quat.to_euler(q, _complete_order(axes))
    e1 = np.stack((e0[:, 0] + np.pi, np.pi - e0[:, 1], e0[:, 2] + np.pi), axis=-1)

    def dropped(e: np.ndarray) -> np.ndarray:
        d = e[:, k:]
        return np.sum(np.abs(d - 2 * np.pi * np.round(d / (2 * np.pi))), axis=-1)

    e = np.where((dropped(e1) < dropped(e0) - 1e-12)[:, None], e1, e0)[:, :k]
    if e.shape[0] == 0:
        return e
    if ref is not None:
        e[0] += 2 * np.pi * np.round((ref[:k] - e[0]) / (2 * np.pi))
    return np.unwrap(e, axis=0)


#: A joint's stored channel angles are written as they are when they give its rotation to this
#: tolerance on ``|<q, q'>|`` (about 1e-4 degrees); they always do for a motion read from BVH.
_SAME_ROTATION = 1e-12


def _rotation_of(angles: np.ndarray, order: str) -> np.ndarray:
    """Quaternions ``(F, 4)`` of one joint's channel angles ``(F, k)`` (radians, file order)."""
    q = quat.axis_quat(order[0], angles[:, 0])
    for i in range(1, len(order)):
        q = quat.mul(q, quat.axis_quat(order[i], angles[:, i]))
    return q


def _stored_angles(motion: Motion) -> dict[int, np.ndarray]:
    """Per joint whose stored channel angles (:attr:`Motion.channel_angles`) still give its
    rotation in every frame, those angles in degrees ``(F, k)``."""
    ang = motion.channel_angles
    sk = motion.skeleton
    if ang is None:
        return {}
    out = {}
    for j in range(sk.n_joints):
        order = sk.rotation_order(j)
        if not order:
            continue
        a = ang[:, j, :len(order)]
        q = _rotation_of(a, order)
        if np.all(np.abs(np.sum(q * motion.rotations[:, j], axis=-1)) >= 1.0 - _SAME_ROTATION):
            out[j] = np.rad2deg(a)
    return out


def _euler_columns(motion: Motion, ref: np.ndarray | None = None) -> dict[int, np.ndarray]:
    """Per joint with rotation channels, its rotation channel values in degrees ``(F, k)``.

    A joint whose angles the motion still carries from its file (:attr:`Motion.channel_angles`)
    gets exactly those. Any other joint gets continuous Euler angles, frame 0 steered by
    ``ref (J, 3)`` radians (default: the skeleton's ``euler_reference``).
    """
    sk = motion.skeleton
    ref = sk.euler_reference if ref is None else ref
    out = _stored_angles(motion)
    groups: dict[str, list[int]] = {}
    for j in range(sk.n_joints):
        order = sk.rotation_order(j)
        if j in out or not order:
            continue
        if len(order) == 3:
            groups.setdefault(order, []).append(j)
        else:
            out[j] = np.rad2deg(_partial_euler(motion.rotations[:, j], order,
                                               None if ref is None else ref[j]))
    for order, js in groups.items():
        q = motion.rotations[:, js]
        r0 = None if ref is None else ref[js]
        e = np.rad2deg(quat.to_euler_continuous(q, order, first_reference=r0, axis=0))
        for i, j in enumerate(js):
            out[j] = e[:, i]
    return out


def _fmt_vec(v: np.ndarray, precision: int) -> str:
    return " ".join(f"{float(x):.{precision}f}" for x in v)


def _channel_values(motion: Motion, order: list[int],
                    ref: np.ndarray | None = None) -> np.ndarray:
    """The frame rows ``(F, C)`` in file column order (joints in ``order``)."""
    sk = motion.skeleton
    F = motion.n_frames
    euler = _euler_columns(motion, ref)
    cols: list[np.ndarray] = []
    for j in order:
        ch = sk.channels[j]
        if not ch:
            continue
        block = np.empty((F, len(ch)))
        pos, rord, rcols = _channel_layout(ch)
        if pos:
            axes = [a for a, _ in pos]
            vals = motion.translations[:, j, axes]
            if not sk.position_absolute[j]:
                vals = vals - sk.offsets[j, axes]
            block[:, [k for _, k in pos]] = vals
        if rord:
            block[:, rcols] = euler[j]
        cols.append(block)
    return np.concatenate(cols, axis=1) if cols else np.zeros((F, 0))


def _format_rows(data: np.ndarray, precision: int) -> str:
    """``'%.{p}f'`` rows joined by spaces and newlines, formatted in large chunks."""
    F, C = data.shape
    if F == 0:
        return ""
    row = " ".join([f"%.{precision}f"] * C) + "\n"
    data = data + 0.0  # no "-0.000000" from an exact negative zero
    chunk = max(1, 200_000 // max(C, 1))
    parts = []
    for a in range(0, F, chunk):
        part = data[a:a + chunk]
        parts.append((row * part.shape[0]) % tuple(part.ravel().tolist()))
    return "".join(parts)


def format_bvh(motion: Motion, precision: int = 6) -> str:
    """BVH text of a motion, in its skeleton's channel layout.

    Parameters
    ----------
    motion : Motion
        Any motion; its skeleton's ``channels`` say what is written per joint,
        ``position_absolute`` whether position channels hold the translation or the translation
        minus OFFSET, and ``euler_reference`` (when present) steers frame 0's Euler angles.
    precision : int
        Decimals of every number written (offsets and channel values in degrees and file
        units). The default 6 reproduces a file written with 6 decimals exactly.

    Returns
    -------
    str
        The file text with ``\\n`` line ends and tab indentation. ``Frame Time`` is the shortest
        decimal whose reciprocal is exactly ``motion.fps`` (or within one ulp where no decimal
        has that property). Joints are written depth first, which
        is the skeleton's own order for any skeleton read from BVH.
    """
    header, order = _format_header(motion.skeleton, motion.n_frames, motion.fps, precision)
    data = _channel_values(motion, order)
    return header + _format_rows(data, precision)


def _format_header(sk, n_frames: int, fps: float, precision: int) -> tuple[str, list[int]]:
    """HIERARCHY and MOTION header text (ending in a newline) and the joints' file order."""
    precision = int(precision)
    if not 0 <= precision <= 17:
        raise BVHError(f"precision must be 0..17 decimals, got {precision}")
    children: list[list[int]] = [[] for _ in range(sk.n_joints)]
    for j in range(1, sk.n_joints):
        children[int(sk.parents[j])].append(j)
    ends: list[list[int]] = [[] for _ in range(sk.n_joints)]
    for e, j in enumerate(sk.end_site_parents):
        ends[int(j)].append(e)
    out = ["HIERARCHY"]
    order: list[int] = []
    # Explicit stack (no recursion limit on deep chains): ("j", joint), ("e", site, depth),
    # ("}", depth).
    stack: list[tuple[str, int, int]] = [("j", 0, 0)]
    while stack:
        kind, k, depth = stack.pop()
        ind = "\t" * depth
        if kind == "}":
            out.append(ind + "}")
        elif kind == "e":
            out += [f"{ind}End Site", ind + "{",
                    f"{ind}\tOFFSET {_fmt_vec(sk.end_site_offsets[k], precision)}", ind + "}"]
        else:
            order.append(k)
            out += [f"{ind}{'ROOT' if k == 0 else 'JOINT'} {sk.names[k]}", ind + "{",
                    f"{ind}\tOFFSET {_fmt_vec(sk.offsets[k], precision)}"]
            if sk.channels[k]:
                out.append(f"{ind}\tCHANNELS {len(sk.channels[k])} {' '.join(sk.channels[k])}")
            stack.append(("}", 0, depth))
            stack.extend(("e", e, depth + 1) for e in reversed(ends[k]))
            stack.extend(("j", c, depth + 1) for c in reversed(children[k]))
    out += ["MOTION", f"Frames: {n_frames}", f"Frame Time: {_frame_time_text(fps)}"]
    return "\n".join(out) + "\n", order



def write_bvh(motion: Motion, path: str | os.PathLike, *, precision: int = 6) -> None:
    """Write a motion as a BVH file (see :func:`format_bvh`), atomically.

    The text is formatted completely first and then written to a temporary file beside ``path``
    that is renamed over ``path`` only when complete: a failure never leaves half a file.
    """
    text = format_bvh(motion, precision)
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)


def _file_order(sk) -> list[int]:
    """Joints in BVH file order (depth first, children in index order)."""
    children: list[list[int]] = [[] for _ in range(sk.n_joints)]
    for j in range(1, sk.n_joints):
        children[int(sk.parents[j])].append(j)
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order


class PoseEncoder:
    """Poses to BVH channel values, chunk after chunk, with Euler angles continuous across chunks.

    The incremental counterpart of :func:`format_bvh`'s channel columns: encoding a motion in
    any number of chunks gives exactly the values of encoding it at once. :class:`BVHWriter`
    writes what it returns; a network output can send the same rows.

    Parameters
    ----------
    skeleton : Skeleton
        Its ``channels`` say what each joint has; ``position_absolute`` whether a position
        channel holds the translation or the translation minus OFFSET; ``euler_reference``
        steers the very first frame's Euler branch.

    Attributes
    ----------
    order : list of int
        Joints in file column order.
    channel_names : list of str
        ``"JOINT.Xrotation"`` etc., one per column.
    """

    def __init__(self, skeleton):
        self.skeleton = skeleton
        self.order = _file_order(skeleton)
        self.channel_names = [f"{skeleton.names[j]}.{c}" for j in self.order
                              for c in skeleton.channels[j]]
        self._ref: np.ndarray | None = None

    @property
    def n_channels(self) -> int:
        """Columns per frame."""
        return len(self.channel_names)

    def reset(self) -> None:
        """Forget the previous chunk (the next chunk starts from the skeleton's reference)."""
        self._ref = None

    def encode(self, motion: Motion) -> np.ndarray:
        """Channel values ``(F, C)`` (degrees and file units) of the next chunk of frames."""
        if motion.skeleton is not self.skeleton:
            self.skeleton.check_same_topology(motion.skeleton, "pose encoder and chunk")
        data = _channel_values(motion, self.order, self._ref)
        if motion.n_frames == 0:
            return data
        # Euler angles of the last frame steer the next chunk's first frame
        ref = np.zeros((self.skeleton.n_joints, 3))
        col = 0
        for j in self.order:
            ch = self.skeleton.channels[j]
            rot = [i for i, c in enumerate(ch) if c.endswith("rotation")]
            if rot:
                ref[j, :len(rot)] = np.deg2rad(data[-1, [col + i for i in rot]])
            col += len(ch)
        self._ref = ref
        return data


class BVHWriter:
    """Write a BVH file chunk by chunk, for motion too long to hold at once.

    The header (with the final frame count, known in advance) is written first, then each
    :meth:`write` appends frame rows (from a :class:`PoseEncoder`, so Euler angles stay
    continuous across chunks). The file is written to a temporary name and renamed only by a
    successful :meth:`close` with exactly ``n_frames`` frames written; on an error (or a wrong
    count) nothing is left behind.

    Use as a context manager::

        with BVHWriter(path, skeleton, n_frames, fps) as w:
            for chunk in chunks:
                w.write(chunk)
    """

    def __init__(self, path: str | os.PathLike, skeleton, n_frames: int, fps: float, *,
                 precision: int = 6):
        precision = int(precision)
        if not 0 <= precision <= 17:
            raise BVHError(f"precision must be 0..17 decimals, got {precision}")
        self.path = path
        self.skeleton = skeleton
        self.n_frames = int(n_frames)
        self.fps = float(fps)
        self.precision = precision
        self.written = 0
        self._header, _ = _format_header(skeleton, self.n_frames, self.fps, precision)
        self._encoder = PoseEncoder(skeleton)
        self._cm = None
        self._fh = None

    def __enter__(self) -> BVHWriter:
        self._cm = atomic_write(self.path, "w", encoding="utf-8", newline="\n")
        self._fh = self._cm.__enter__()
        self._fh.write(self._header)
        return self

    def write(self, motion: Motion) -> None:
        """Append the frames of ``motion`` (same skeleton topology and channels)."""
        if self._fh is None:
            raise BVHError("BVHWriter.write called outside its 'with' block", str(self.path))
        if self.written + motion.n_frames > self.n_frames:
            raise BVHError(f"writing {self.written + motion.n_frames} frames, but the header "
                           f"declares {self.n_frames}", str(self.path))
        if motion.n_frames == 0:
            return
        data = self._encoder.encode(motion)
        self._fh.write(_format_rows(data, self.precision))
        self.written += motion.n_frames

    def __exit__(self, exc_type, exc, tb) -> bool:
        cm, self._cm, self._fh = self._cm, None, None
        if exc_type is None and self.written != self.n_frames:
            exc = BVHError(f"wrote {self.written} frames, but the header declares "
                           f"{self.n_frames}", str(self.path))
            cm.__exit__(BVHError, exc, None)
            raise exc
        return bool(cm.__exit__(exc_type, exc, tb))
