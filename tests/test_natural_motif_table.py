"""One table of motifs: the pictures, the web page (through /api/motifs) and the
motif vocabulary all read MOTIF_TABLE; no second list of colours or names."""
from __future__ import annotations

import re
from pathlib import Path

from starlette.testclient import TestClient

from bmsdb.archive import Archive
from bmsdb.motifs import DESCRIPTOR_SIZE, MOTIF_TABLE, MOTIFS, descriptor
from bmsdb.picture import MOTIF_COLOURS
from bmsdb.web import open_app

STATIC = Path(__file__).resolve().parent.parent / "bmsdb" / "web" / "static"


def test_the_table_is_the_vocabulary_and_the_picture_colours():
    assert MOTIFS == tuple(k.name for k in MOTIF_TABLE) and len(set(MOTIFS)) == 9
    for k in MOTIF_TABLE:
        assert re.fullmatch(r"#[0-9a-f]{6}", k.colour) and k.help
        assert MOTIF_COLOURS[k.name] == tuple(int(k.colour[i:i + 2], 16) for i in (1, 3, 5))
    assert len({k.colour for k in MOTIF_TABLE}) == len(MOTIF_TABLE)


def test_descriptor_slots_point_at_each_motif():
    import numpy as np
    from bmsdb.motifs import Finding
    z = np.zeros((60, 60))
    for k in MOTIF_TABLE:
        d = descriptor([Finding(k.name, 10, 40, 0.7)], z, z, np.ones(60), 30.0)
        coverage, score = k.descriptor_slots
        assert d.shape == (DESCRIPTOR_SIZE,) and d[coverage] == 0.5 and abs(d[score] - 0.7) < 1e-6
        others = [s for o in MOTIF_TABLE if o is not k for s in o.descriptor_slots]
        assert not d[others].any()


def test_the_page_reads_the_table_from_the_api(tmp_path):
    with Archive.init(tmp_path / "a"):
        pass
    with TestClient(open_app(tmp_path / "a", warm=False)) as client:
        served = client.get("/api/motifs").json()["motifs"]
    assert [m["name"] for m in served] == list(MOTIFS)
    assert [m["colour"] for m in served] == [k.colour for k in MOTIF_TABLE]
    assert all(m["help"] and len(m["descriptor_slots"]) == 2 for m in served)
    scripts = "".join(p.read_text() for p in STATIC.glob("*.js"))
    assert "/api/motifs" in scripts
    # no colour or motif name written into the page's scripts
    assert not any(k.colour in scripts or f"{k.name}:" in scripts for k in MOTIF_TABLE)
