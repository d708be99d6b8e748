"""The archives slamdesk writes (slamdesk/npz.py): what numpy and the zip format read back."""

import zipfile

import numpy as np

from slamdesk.npz import NpzAppender, iter_npz_rows, save_npz


def test_arrays_deflated_only_where_it_shrinks_them_and_read_back_whole(tmp_path):
    """Float coordinates (deflate saves ~12%) are stored, indices and flags deflated; np.load reads
    both, and a stored member's bytes changed on disk fail its CRC."""
    rng = np.random.default_rng(0)
    xyz = rng.normal(scale=10.0, size=(400_000, 3))
    scan = np.repeat(np.arange(4000, dtype=np.int32), 100)
    save_npz(tmp_path / "a.npz", xyz=xyz, scan_index=scan, empty=np.zeros((0, 3)))
    with zipfile.ZipFile(tmp_path / "a.npz") as zf:
        kinds = {i.filename: i.compress_type for i in zf.infolist()}
        assert zf.testzip() is None
    assert kinds == {"xyz.npy": zipfile.ZIP_STORED, "scan_index.npy": zipfile.ZIP_DEFLATED,
                     "empty.npy": zipfile.ZIP_DEFLATED}
    got = np.load(tmp_path / "a.npz")
    assert np.array_equal(got["xyz"], xyz) and np.array_equal(got["scan_index"], scan) and got["empty"].shape == (0, 3)
    assert (tmp_path / "a.npz").stat().st_size < xyz.nbytes + scan.nbytes / 10

    out = NpzAppender(tmp_path / "c.npz", xyz=(np.float64, (3,)), coloured=(np.bool_, ()))
    for k in range(0, len(xyz), 150_000):
        out.append(xyz=xyz[k: k + 150_000], coloured=scan[k: k + 150_000] % 3 == 0)
    out.close()
    with zipfile.ZipFile(tmp_path / "c.npz") as zf:
        assert [i.compress_type for i in zf.infolist()] == [zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED]
    rows = list(iter_npz_rows(tmp_path / "c.npz", ("xyz", "coloured"), rows=100_000))
    assert np.array_equal(np.concatenate([r["xyz"] for r in rows]), xyz)
    assert np.array_equal(np.concatenate([r["coloured"] for r in rows]), scan % 3 == 0)

    data = bytearray((tmp_path / "a.npz").read_bytes())
    data[1000] ^= 0xFF  # inside the stored coordinates
    (tmp_path / "bad.npz").write_bytes(bytes(data))
    with zipfile.ZipFile(tmp_path / "bad.npz") as zf:
        assert zf.testzip() == "xyz.npy"
