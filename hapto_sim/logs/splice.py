"""MCAP message records of rows of JSON messages spliced from orjson's text: the session
recorder's observation topics, a second's rows (``/master``, ``/slave``, ``/hardware``, a
hundred rows of three messages) in one pass.

:class:`Splice` holds the messages' constant text around their pieces (a topic's message is
``c0 stamp c1 field₁ c2 … fieldₙ cₙ₊₁``, the fields' rows taken from orjson's text of the
fields' column blocks, :meth:`~hapto_sim.logs.layout._MessageFormat.encode_text`). Its
:meth:`Splice.payloads` are the messages (``bytes.split`` and one ``%`` per message), and
:meth:`Splice.records` the messages' MCAP ``Message`` records (head and payload, as the writer
lays them into a chunk) with each record's offset: by the compiled ``_splice`` library when it
is built (one call, no Python per message), else by :meth:`Splice.records_reference` (the
payloads, then a ``struct`` head each), the same bytes (tests/test_log_encoding.py). A missing
or stale library falls back to the reference with one warning.
"""

from __future__ import annotations

import ctypes
import functools
import operator
import struct
import warnings
from collections.abc import Sequence
from itertools import accumulate, repeat

import numpy as np

from hapto_sim import native

#: _splice.c's HAPTO_SPLICE_LAYOUT.
_LAYOUT = 1
#: An MCAP Message record's head: opcode, length, channel id, sequence, log and publish time.
MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE = 0x05


@functools.cache
def compiled() -> ctypes.CDLL | None:
    """The compiled splice (None, with a warning once, if it is missing or stale)."""
    try:
        lib = native.load_extension(__file__, "_splice", "hapto_splice_layout", _LAYOUT)
        lib.hapto_splice.restype = ctypes.c_int64
        lib.hapto_splice.argtypes = (
            [ctypes.c_char_p, ctypes.c_int64, ctypes.c_int64, ctypes.c_int64, ctypes.c_int64]
            + [ctypes.c_void_p] * 7
            + [ctypes.c_int64, ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p, ctypes.c_void_p]
        )
    except (OSError, AttributeError) as exc:
        warnings.warn(
            f"hapto_sim: compiled log records unavailable, using Python's ({exc})",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    return lib


class Splice:
    """The messages of ``templates`` (one per topic: its text with ``%s`` for the stamp, then
    for each field's row) from orjson's text of ``n_blocks`` column blocks and the stamps;
    ``fields[j]``: the blocks of topic j's fields, in order.

    Args:
        compiled: Use the compiled library if it is built (False: the reference).
    """

    def __init__(
        self,
        templates: Sequence[bytes],
        fields: Sequence[Sequence[int]],
        n_blocks: int,
        *,
        compiled: bool = True,
    ) -> None:
        self.templates = tuple(templates)
        self.fields = tuple(tuple(f) for f in fields)
        self.n_blocks = n_blocks
        consts = [t.split(b"%s") for t in self.templates]
        for c, f in zip(consts, self.fields, strict=True):
            if len(c) != len(f) + 2:
                raise ValueError("a template needs one %s for the stamp and one per field")
        flat = [piece for c in consts for piece in c]
        self._consts = b"".join(flat)
        self._const_at = np.array(list(accumulate(map(len, flat), initial=0)), dtype=np.int64)
        self._nfields = np.array([len(f) for f in self.fields], dtype=np.int64)
        self._field_block = np.array([b for f in self.fields for b in f], dtype=np.int64)
        self._const_size = sum(map(len, flat))
        self._lib = None if not compiled else globals()["compiled"]()
        self._out = bytearray()
        self._pieces = np.empty(0, dtype=np.int64)

    def payloads(self, text: bytes) -> list[bytes]:
        """The messages, row by row, each row's topics in order."""
        head, _, times = text[3:-1].rpartition(b"]],[")
        columns = [block.split(b"],[") for block in head.split(b"]],[[")]
        stamps = times[:-1].split(b",")
        k = len(self.templates)
        out: list[bytes] = [b""] * (len(stamps) * k)
        for j, (template, index) in enumerate(zip(self.templates, self.fields, strict=True)):
            rows = zip(stamps, *[columns[i] for i in index], strict=True)
            out[j::k] = map(template.__mod__, rows)
        return out

    def records(
        self, text: bytes, m: int, cids: Sequence[int], seq0: Sequence[int], ns: np.ndarray,
        base: int,
    ) -> tuple[bytes, list[int]]:  # fmt: skip
        """The ``m`` rows' message records (one a topic, channel ``cids[j]``, sequence
        ``seq0[j] + row``, log and publish time ``ns[row]`` [ns]) and their offsets (``base``
        plus their positions), as :meth:`records_reference` gives them.

        Raises:
            ValueError: the text does not hold ``m`` rows of the blocks and the stamps.
        """
        lib = self._lib
        if lib is None:
            return self.records_reference(text, m, cids, seq0, ns, base)
        k = len(self.templates)
        cap = len(text) + m * k * (MESSAGE_HEAD.size + 24) + m * self._const_size
        if len(self._out) < cap:
            self._out = bytearray(cap)
        need = 2 * (self.n_blocks + 1) * m
        if self._pieces.shape[0] < need:
            self._pieces = np.empty(need, dtype=np.int64)
        offsets = np.empty(m * k, dtype=np.int64)
        c = np.array(cids, dtype=np.int64)
        s = np.array(seq0, dtype=np.int64)
        t = np.ascontiguousarray(ns, dtype=np.int64)
        out = (ctypes.c_char * len(self._out)).from_buffer(self._out)
        n = lib.hapto_splice(
            text, len(text), m, self.n_blocks, k,
            self._nfields.ctypes.data, self._field_block.ctypes.data, self._consts,
            self._const_at.ctypes.data, c.ctypes.data, s.ctypes.data, t.ctypes.data,
            base, ctypes.addressof(out), len(self._out), offsets.ctypes.data,
            self._pieces.ctypes.data,
        )  # fmt: skip
        del out  # (the bytearray may be resized again only without an export)
        if n < 0:
            raise ValueError(f"cannot splice the log's records ({'text' if n == -1 else 'size'})")
        return bytes(memoryview(self._out)[:n]), offsets.tolist()

    def records_reference(
        self, text: bytes, m: int, cids: Sequence[int], seq0: Sequence[int], ns: np.ndarray,
        base: int,
    ) -> tuple[bytes, list[int]]:  # fmt: skip
        """:meth:`records` with :meth:`payloads` and a ``struct`` head per record."""
        payloads = self.payloads(text)
        k = len(self.templates)
        if len(payloads) != m * k:
            raise ValueError(f"cannot splice the log's records ({len(payloads)} for {m} rows)")
        n = m * k
        sizes = list(map(len, payloads))
        lengths = list(map(operator.add, sizes, repeat(22)))  # a record's, after its opcode
        records = map(operator.add, sizes, repeat(MESSAGE_HEAD.size))
        offsets = list(accumulate(records, initial=base))
        times = np.repeat(np.asarray(ns, dtype=np.int64), k).tolist()
        seqs = (np.arange(m)[:, None] + np.array(seq0, dtype=np.int64)).ravel().tolist()
        parts: list[bytes] = [b""] * (2 * n)
        parts[::2] = map(
            MESSAGE_HEAD.pack, repeat(_MESSAGE, n), lengths, list(cids) * m, seqs, times, times
        )
        parts[1::2] = payloads
        return b"".join(parts), offsets[:n]
