"""Coverage-guided fuzzing of the ASF and AMC readers with atheris.

    .venv/bin/python bench/fuzz/fuzz_readers.py amc  -max_total_time=120 corpus-amc/
    .venv/bin/python bench/fuzz/fuzz_readers.py asf  -max_total_time=120 corpus-asf/

Seeds: the real files in fixtures/cmu. Anything but a BmsdbError with file and
line is a crash (atheris stops and writes the input as crash-*); such inputs
are kept in fixtures/fuzz/ and replayed by tests/test_fuzz_readers.py.
"""
import sys
from pathlib import Path

import atheris

with atheris.instrument_imports():
    import bmsdb
    from bmsdb.errors import AsfError, BmsdbError
    from bmsdb.io._text import decode_text
    from bmsdb.io.amc import parse_amc
    from bmsdb.io.asf import parse_asf

ROOT = Path(__file__).resolve().parents[2]
SKELETON = bmsdb.read_asf(ROOT / "fixtures" / "cmu" / "09.asf")


def check(exc: BmsdbError) -> None:
    if exc.file is None or exc.line is None:
        raise RuntimeError(f"error without file or line: {exc!r}")


def one_amc(data: bytes) -> None:
    try:
        motion = parse_amc(data, SKELETON, path="fuzz.amc")
    except BmsdbError as exc:
        check(exc)
        return
    import numpy as np
    if not np.isfinite(motion.values).all():
        raise RuntimeError("non-finite values read")


def one_asf(data: bytes) -> None:
    try:
        parse_asf(decode_text(data, "fuzz.asf", "ASF", AsfError), path="fuzz.asf")
    except BmsdbError as exc:
        check(exc)


def main():
    kind = sys.argv.pop(1)
    corpus = [a for a in sys.argv[1:] if not a.startswith("-")]
    for folder in corpus:  # seed an empty corpus folder with the real files
        Path(folder).mkdir(parents=True, exist_ok=True)
        if not any(Path(folder).iterdir()):
            for f in sorted((ROOT / "fixtures" / "cmu").glob(f"*.{kind}")):
                data = f.read_bytes()
                (Path(folder) / f.name).write_bytes(data[:20000] if kind == "amc" else data)
    atheris.Setup(sys.argv, one_amc if kind == "amc" else one_asf)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
