"""Where the volume sits in the world: NIfTI sform/qform, NRRD space
directions and DICOM orientation become the brick file's frame (a direction
matrix and RAS/LPS), and pictures are of the world: a flipped or rotated
file renders as the same data resampled into the world's axes would. The
real oblique, flipped 4-D NIfTI nibabel ships builds with nibabel's affine."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

nb = pytest.importorskip("nibabel")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "python"))
import brickvol  # noqa: E402

BT = os.environ.get("BRICKTOOL", "build/bricktool/bricktool")
BR = os.environ.get("BRICKRENDER", "build/brickrender/brickrender")
QUICK = bool(os.environ.get("BV_QUICK"))  # the sanitizer pass: a flip and a turn, the Release pass all
EXAMPLE4D = os.path.join(os.path.dirname(nb.__file__), "tests", "data", "example4d.nii.gz")


def run(*cmd, ok=True):
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if ok:
        assert p.returncode == 0, p.stderr
    return p


def volume():
    """An asymmetric volume (x, y, z): a mirror or a turn shows in the picture."""
    x, y, z = np.meshgrid(np.linspace(-1, 1, 30), np.linspace(-1, 1, 24), np.linspace(-1, 1, 18),
                          indexing="ij")
    v = np.exp(-((x - 0.45) ** 2 + (y + 0.2) ** 2 + z ** 2) * 6) + 0.6 * np.exp(-((x + 0.3) ** 2 + (y - 0.4) ** 2
                                                                                  + (z - 0.3) ** 2) * 12)
    return (v * 200).astype(np.uint8)


def picture(src, tmp, name, *flags, build=()):
    bv = tmp / (name + ".bv")
    run(BT, "build", src, "--brick", 16, "--levels", 1, "--quiet", "-o", bv, *build)
    (tmp / "tf.json").write_text(json.dumps({"colors": [[0, 0.1, 0.2, 0.9], [255, 1, 0.5, 0.1]],
                                             "opacity": [[0, 0], [30, 0], [255, 0.4]]}))
    npy = tmp / (name + ".npy")
    run(BR, bv, "-o", tmp / (name + ".png"), "--float", npy, "--tf", tmp / "tf.json", "--width", 64,
        "--height", 56, "--azimuth", 35, "--elevation", 25, "--quiet", *flags)
    return bv, np.load(npy)


@pytest.mark.parametrize("case", ["flip-x", "oblique"] if QUICK else ["flip-x", "flip-xz", "turn-z", "oblique"])
def test_frame_renders_as_the_world(tmp_path, case):
    """The file's data in a frame, against the same world resampled onto the
    axes (exactly, for flips and quarter turns): the same picture."""
    a = volume()
    sp = np.array([1.5, 1.0, 2.0])
    if case == "flip-x":
        m, b = np.diag([-1, 1, 1]), a[::-1]
    elif case == "flip-xz":
        m, b = np.diag([-1, 1, -1]), a[::-1, :, ::-1]
    elif case == "turn-z":  # voxel x along world y, voxel y along world -x
        m, b = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]), np.transpose(a, (1, 0, 2))[::-1]
    else:
        t = np.radians(30)
        m, b = np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]]), None
    aff = np.eye(4)
    aff[:3, :3] = m * sp[None, :]
    aff[:3, 3] = [10, -20, 5]
    nb.save(nb.Nifti1Image(a, aff), tmp_path / "framed.nii")
    bv, got = picture(tmp_path / "framed.nii", tmp_path, "framed")
    with brickvol.open(bv) as f:
        np.testing.assert_allclose(f.affine, aff, atol=1e-6)
        assert f.space == "RAS" and f.axes == "".join(nb.aff2axcodes(aff))
    info = run(BT, "info", bv).stdout
    assert "frame        RAS, voxel axes " + "".join(nb.aff2axcodes(aff)) in info
    if b is None:  # oblique: the same world in the volume's own axes, turned back by the camera
        _, ident = picture(tmp_path / "framed.nii", tmp_path, "plain", "--azimuth", 5,
                           build=("--direction", "1,0,0,0,1,0,0,0,1"))
        assert np.abs(got - ident).max() < 2e-3
        return
    # the same world, stored along the axes: origin where its first voxel sits
    spb = np.abs(m) @ sp
    corner = aff @ np.array([[i, j, k, 1] for i in (0, a.shape[0] - 1) for j in (0, a.shape[1] - 1)
                             for k in (0, a.shape[2] - 1)]).T
    aff2 = np.diag(list(spb) + [1])
    aff2[:3, 3] = corner[:3].min(axis=1)
    nb.save(nb.Nifti1Image(np.ascontiguousarray(b), aff2), tmp_path / "world.nii")
    _, want = picture(tmp_path / "world.nii", tmp_path, "world")
    assert np.abs(got - want).max() < 2e-3, "differs by %g" % np.abs(got - want).max()
    lit = ("--shade", "--light", "1,0.4,0.8")  # a light fixed in the world lights both alike
    _, got_lit = picture(tmp_path / "framed.nii", tmp_path, "framed_lit", *lit)
    _, want_lit = picture(tmp_path / "world.nii", tmp_path, "world_lit", *lit)
    assert np.abs(got_lit - want_lit).max() < 2e-3, "shaded: %g" % np.abs(got_lit - want_lit).max()
    # clipping in world coordinates cuts both alike: a box keeping world x above the middle, a plane
    lo, hi = corner[:3].min(axis=1) - 1, corner[:3].max(axis=1) + 1
    lo[0] = 0.5 * (lo[0] + hi[0])
    for clip in (("--clip-box", ",".join("%g" % v for v in list(lo) + list(hi))),
                 ("--clip-plane", "0.6,-0.8,0,%g" % (0.6 * lo[0] - 0.8 * 0.5 * (lo[1] + hi[1])))):
        _, got_c = picture(tmp_path / "framed.nii", tmp_path, "framed_c", "--clip-world", *clip)
        _, want_c = picture(tmp_path / "world.nii", tmp_path, "world_c", "--clip-world", *clip)
        assert np.abs(got_c - want_c).max() < 2e-3, "%s: %g" % (clip[0], np.abs(got_c - want_c).max())
        assert np.abs(got_c - got).max() > 0.05  # it clipped something
    if case != "turn-z":  # a mirror is not a turn: the unframed data look different
        run(BT, "build", tmp_path / "framed.nii", "--direction", "1,0,0,0,1,0,0,0,1", "--brick", 16,
            "--levels", 1, "--quiet", "-o", tmp_path / "forced.bv")
        npy = tmp_path / "forced.npy"
        run(BR, tmp_path / "forced.bv", "-o", tmp_path / "forced.png", "--float", npy, "--tf",
            tmp_path / "tf.json", "--width", 64, "--height", 56, "--azimuth", 35, "--elevation", 25,
            "--quiet")
        assert np.abs(np.load(npy) - want).max() > 0.05


def test_real_oblique_4d_nifti(tmp_path):
    if not os.path.exists(EXAMPLE4D):
        pytest.skip("python3-nibabel's test data is not installed")
    img = nb.load(EXAMPLE4D)
    bv = tmp_path / "e.bv"
    run(BT, "build", EXAMPLE4D, "--brick", 16, "--quiet", "-o", bv)
    with brickvol.open(bv) as f:
        assert f.steps == 2 and f.axes == "".join(nb.aff2axcodes(img.affine)) == "LAS"
        np.testing.assert_allclose(f.affine, img.affine, atol=1e-4)
        np.testing.assert_array_equal(f.step(1).read(), np.asarray(img.dataobj)[..., 1].transpose(2, 1, 0))
    run(BR, bv, "--time", 1, "-o", tmp_path / "e.png", "--width", 48, "--height", 48, "--quiet")


def test_nrrd_and_dicom_frames(tmp_path):
    a = volume()
    raw = a.transpose(2, 1, 0).tobytes()  # x fastest
    hdr = ("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 30 24 18\nencoding: raw\n"
           "space: left-posterior-superior\nspace directions: (0,1,0) (-1,0,0) (0,0,2)\n"
           "space origin: (1,2,3)\n\n")
    (tmp_path / "t.nrrd").write_bytes(hdr.encode() + raw)
    run(BT, "build", tmp_path / "t.nrrd", "--brick", 16, "--quiet", "-o", tmp_path / "t.bv")
    with brickvol.open(tmp_path / "t.bv") as f:
        assert f.space == "LPS" and f.axes == "PRS" and f.spacing == (1, 1, 2)
        np.testing.assert_allclose(f.affine[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 2]], atol=1e-12)
    pydicom = pytest.importorskip("pydicom")
    from pydicom.data import get_testdata_file
    ds = pydicom.dcmread(get_testdata_file("MR_small.dcm"))
    ds.ImageOrientationPatient = [0, 1, 0, 0, 0, -1]  # a sagittal slice
    ds.save_as(tmp_path / "sag.dcm")
    i = json.loads(run(BT, "info", "--json", tmp_path / "sag.dcm").stdout)
    assert "frame LPS, axes PIR" in i["note"]  # rows +y, columns -z, slices along -x
    run(BT, "build", tmp_path / "sag.dcm", "--quiet", "-o", tmp_path / "sag.bv")
    with brickvol.open(tmp_path / "sag.bv") as f:
        assert f.axes == "PIR" and f.space == "LPS"


def test_hdf5_frame_attributes(tmp_path):
    """HDF5 has no frame of its own: --origin-attr and --direction-attr name the dataset's
    attributes that hold one; a sheared matrix and a missing attribute are refused by name."""
    h5py = pytest.importorskip("h5py")
    a = volume().transpose(2, 1, 0)  # (z, y, x)
    with h5py.File(tmp_path / "f.h5", "w") as h:
        d = h.create_dataset("v", data=a)
        d.attrs["sp"], d.attrs["org"] = [0.5, 1, 2], [10, -5, 3]
        d.attrs["dir"] = [0, -1, 0, 1, 0, 0, 0, 0, 1]
        d.attrs["shear"] = [1, 0.5, 0, 0, 1, 0, 0, 0, 1]
    src = f"{tmp_path / 'f.h5'}:/v"
    run(BT, "build", src, "--spacing-attr", "sp", "--origin-attr", "org", "--direction-attr", "dir",
        "--space", "lps", "--brick", 16, "--quiet", "-o", tmp_path / "f.bv")
    with brickvol.open(tmp_path / "f.bv") as f:
        np.testing.assert_allclose(f.affine, [[0, -1, 0, 10], [0.5, 0, 0, -5], [0, 0, 2, 3], [0, 0, 0, 1]])
        assert f.space == "LPS" and f.axes == "PRS"
    for attr, text in (("shear", "'shear': the voxel axes are not perpendicular"),
                       ("nope", "has no attribute 'nope'")):
        p = run(BT, "build", src, "--direction-attr", attr, "-o", tmp_path / "x.bv", ok=False)
        assert p.returncode == 2 and text in p.stderr and not (tmp_path / "x.bv").exists()
