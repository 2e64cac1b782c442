"""fTetWild in a fresh process, with its one random draw fixed: ``python ftetwild_worker.py IN OUT``
reads V, F, edge_length, epsilon and threads from the .npz IN and writes points, tets and seeded
to the .npz OUT. Standalone (numpy and pytetwild only), so it starts in about half a second.

fTetWild inserts the input triangles in a shuffled order seeded from ``std::random_device``
(``sort_input_faces``; fTetWild issue 72), the one reason the same input gave a different mesh each
run (a 40 x 10 x 10 box: 310-660 tets). pytetwild exposes neither a seed nor fTetWild's
``not_sort_input``, so :func:`fixed_seed` points the wrapper's import of
``std::random_device::_M_getval`` at libc's ``getpagesize`` (returns 4096, no side effects): the
shuffle is then seeded with a constant. A fresh process, because fTetWild keeps global state
between calls (caches, counters, its own generator): a second mesh in one process differs from
the first.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys

import numpy as np

#: The libstdc++ entry point through which fTetWild draws its shuffle seed.
RANDOM_DEVICE_SYMBOL = b"_ZNSt13random_device9_M_getvalEv"
_RELA = np.dtype([("offset", "<u8"), ("info", "<u8"), ("addend", "<i8")])
_SYM = np.dtype([("name", "<u4"), ("info", "u1"), ("other", "u1"), ("shndx", "<u2"), ("value", "<u8"),
                 ("size", "<u8")])
_SHDR = np.dtype([("name", "<u4"), ("type", "<u4"), ("flags", "<u8"), ("addr", "<u8"), ("offset", "<u8"),
                  ("size", "<u8"), ("link", "<u4"), ("info", "<u4"), ("addralign", "<u8"), ("entsize", "<u8")])


def import_slots(path: str, symbol: bytes) -> list[int]:
    """Offsets (bytes from the load base) of the GOT slots through which the 64-bit little-endian
    ELF shared object ``path`` calls the imported ``symbol``; [] for any other file."""
    with open(path, "rb") as fh:
        data = fh.read()
    if data[:6] != b"\x7fELF\x02\x01":
        return []
    shoff, = np.frombuffer(data, "<u8", 1, 0x28)
    shnum, = np.frombuffer(data, "<u2", 1, 0x3C)
    sh = np.frombuffer(data, _SHDR, int(shnum), int(shoff))
    slots = []
    for rel in sh[sh["type"] == 4]:  # SHT_RELA, each against its symbol table sh_link
        symtab = sh[rel["link"]]
        strtab = sh[symtab["link"]]
        r = np.frombuffer(data, _RELA, int(rel["size"]) // _RELA.itemsize, int(rel["offset"]))
        syms = np.frombuffer(data, _SYM, int(symtab["size"]) // _SYM.itemsize, int(symtab["offset"]))
        kind, index = r["info"] & 0xFFFFFFFF, r["info"] >> 32
        for k in np.flatnonzero(np.isin(kind, (6, 7))):  # R_X86_64_GLOB_DAT, R_X86_64_JUMP_SLOT
            start = int(strtab["offset"]) + int(syms[index[k]]["name"])
            if data[start:data.index(b"\0", start)] == symbol:
                slots.append(int(r[k]["offset"]))
    return slots


def _mappings(path: str) -> list[tuple[int, int, str, int]]:
    """(start, end, permissions, file offset) of each mapping of ``path`` in this process."""
    real = os.path.realpath(path)
    out = []
    with open("/proc/self/maps") as fh:
        for line in fh:
            parts = line.split(maxsplit=5)
            if len(parts) == 6 and parts[5].strip() == real:
                start, end = (int(x, 16) for x in parts[0].split("-"))
                out.append((start, end, parts[1], int(parts[2], 16)))
    return out


@contextlib.contextmanager
def fixed_seed(module):
    """Within the block, the compiled extension ``module`` (pytetwild's wrapper) gets a constant
    from ``std::random_device``, so fTetWild's triangle insertion order repeats. Yields True when
    that took effect, False where it could not (not Linux x86-64, another build)."""
    path = getattr(module, "__file__", None)
    maps = _mappings(path) if path and sys.platform == "linux" and os.uname().machine == "x86_64" else []
    base = next((start for start, _, _, offset in maps if offset == 0), None)
    slots = [base + s for s in import_slots(path, RANDOM_DEVICE_SYMBOL)] if base is not None else []
    if not slots:
        yield False
        return
    libc = ctypes.CDLL(None, use_errno=True)
    libc.mprotect.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    constant = ctypes.cast(libc.getpagesize, ctypes.c_void_p).value  # int f(void): 4096, no side effects
    page = os.sysconf("SC_PAGE_SIZE")
    cells = [ctypes.c_uint64.from_address(a) for a in slots]
    saved = [c.value for c in cells]
    writable = [any(s <= a < e and "w" in perm for s, e, perm, _ in maps) for a in slots]

    def write(values):
        for a, c, v, w in zip(slots, cells, values, writable):
            if not w:  # a slot in the read-only (RELRO) part: open its page for the write, then close it
                libc.mprotect(a // page * page, page, 3)  # PROT_READ | PROT_WRITE
            c.value = v
            if not w:
                libc.mprotect(a // page * page, page, 1)  # PROT_READ

    write([constant] * len(cells))
    try:
        yield True
    finally:
        write(saved)


def main(src: str, dst: str) -> None:
    import pytetwild
    from pytetwild import PyfTetWildWrapper

    d = np.load(src)
    with fixed_seed(PyfTetWildWrapper) as seeded:
        points, tets = pytetwild.tetrahedralize(d["V"], d["F"], edge_length_abs=float(d["edge_length"]),
                                                epsilon=float(d["epsilon"]), quiet=True,
                                                num_threads=int(d["threads"]))
    np.savez(dst, points=np.asarray(points, dtype=np.float64), tets=np.asarray(tets, dtype=np.int64),
             seeded=seeded)


if __name__ == "__main__":
    main(*sys.argv[1:3])
