"""Repack a wheel without some of its files (and optionally with LZMA compression), so that a
peer library fits the GPU machine's 64 MiB transfer limit. Standalone: needs no boundtree.

    python3 python/boundtree/bench/repack_wheel.py IN.whl OUT_DIR \
        --drop 'warp/bin/warp-clang.so' --drop 'warp/examples/*' --drop 'warp/tests/*' --lzma

The output keeps the input's file name (a valid wheel name), its METADATA and WHEEL files, and
gets a RECORD rewritten from the files it keeps (sha256 + size per file, as PEP 376/427 ask).
--lzma stores members with ZIP_LZMA (method 14), which Python's zipfile (and so pip) reads.
"""

from __future__ import annotations

import argparse
import base64
import fnmatch
import hashlib
import os
import sys
import zipfile


def _record_hash(data: bytes) -> str:
    digest = hashlib.sha256(data).digest()
    return "sha256=" + base64.urlsafe_b64encode(digest).rstrip(b"=").decode("ascii")


def repack(src: str, out_dir: str, drop: list[str], use_lzma: bool = False) -> str:
    os.makedirs(out_dir, exist_ok=True)
    dst = os.path.join(out_dir, os.path.basename(src))
    if os.path.abspath(dst) == os.path.abspath(src):
        raise SystemExit("output would overwrite the input; choose another OUT_DIR")
    method = zipfile.ZIP_LZMA if use_lzma else zipfile.ZIP_DEFLATED
    kept, dropped = [], []
    with zipfile.ZipFile(src) as zin:
        names = zin.namelist()
        records = [n for n in names if n.endswith(".dist-info/RECORD")]
        if len(records) != 1:
            raise SystemExit(f"{src}: expected one .dist-info/RECORD, found {records}")
        record_name = records[0]
        tmp = dst + ".tmp"
        with zipfile.ZipFile(tmp, "w", compression=method, allowZip64=True) as zout:
            lines = []
            for info in zin.infolist():
                name = info.filename
                if name == record_name:
                    continue
                if any(fnmatch.fnmatch(name, pat) for pat in drop):
                    dropped.append((name, info.file_size))
                    continue
                data = zin.read(info)
                new = zipfile.ZipInfo(name, date_time=info.date_time)
                new.external_attr = info.external_attr
                new.compress_type = zipfile.ZIP_STORED if name.endswith("/") else method
                if use_lzma:
                    zout.writestr(new, data)
                else:
                    zout.writestr(new, data, compresslevel=9)
                if not name.endswith("/"):
                    lines.append(f"{name},{_record_hash(data)},{len(data)}")
                    kept.append((name, len(data)))
            lines.append(f"{record_name},,")
            rec = zipfile.ZipInfo(record_name, date_time=(2024, 1, 1, 0, 0, 0))
            rec.external_attr = 0o644 << 16
            rec.compress_type = zipfile.ZIP_DEFLATED
            zout.writestr(rec, "\n".join(lines) + "\n")
    os.replace(tmp, dst)
    print(f"{dst}: kept {len(kept)} files ({sum(s for _, s in kept) / 1e6:.1f} MB unpacked), "
          f"dropped {len(dropped)} ({sum(s for _, s in dropped) / 1e6:.1f} MB), "
          f"wheel {os.path.getsize(dst) / 1e6:.1f} MB (was {os.path.getsize(src) / 1e6:.1f} MB)")
    return dst


def verify(path: str) -> None:
    """Checks every RECORD entry against the archive (what pip checks on install)."""
    with zipfile.ZipFile(path) as z:
        rec = [n for n in z.namelist() if n.endswith(".dist-info/RECORD")][0]
        entries = [l.split(",") for l in z.read(rec).decode().splitlines() if l]
        listed = set()
        for name, h, size in entries:
            listed.add(name)
            if not h:
                continue
            data = z.read(name)
            if _record_hash(data) != h or len(data) != int(size):
                raise SystemExit(f"{path}: RECORD mismatch for {name}")
        missing = [n for n in z.namelist() if not n.endswith("/") and n not in listed]
        if missing:
            raise SystemExit(f"{path}: files not in RECORD: {missing[:5]}")
    print(f"{path}: RECORD verified ({len(entries)} entries)")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("wheel")
    p.add_argument("out_dir")
    p.add_argument("--drop", action="append", default=[], help="glob of archive paths to leave out (repeatable)")
    p.add_argument("--lzma", action="store_true", help="compress members with LZMA instead of deflate")
    a = p.parse_args(argv)
    verify(repack(a.wheel, a.out_dir, a.drop, a.lzma))
    return 0


if __name__ == "__main__":
    sys.exit(main())
