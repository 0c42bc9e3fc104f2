#!/usr/bin/env python3
"""mkcorpus_dicom.py - writes the seed corpus and the must-fail inputs of the
DICOM fuzz target into tests/fuzz/corpus/dicom/ and tests/fuzz/bad/dicom/
(with EXPECT: "FILE CODE TEXT", checked by fuzz_replay --expect). The files
are written here with pydicom (Debian's python3-pydicom): small images of
each pixel type, rescaled, big-endian, several frames; and damaged ones."""
import io
import os

import numpy as np
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import ExplicitVRBigEndian, ExplicitVRLittleEndian, generate_uid

HERE = os.path.dirname(os.path.abspath(__file__))


def put(kind, name, data):
    d = os.path.join(HERE, kind, "dicom")
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def image(a, signed=False, slope=None, frames=False, big=False):
    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.TransferSyntaxUID = ExplicitVRBigEndian if big else ExplicitVRLittleEndian
    ds.file_meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.2"
    ds.file_meta.MediaStorageSOPInstanceUID = generate_uid()
    ds.SOPClassUID, ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPClassUID, ds.file_meta.MediaStorageSOPInstanceUID
    ds.Modality, ds.SeriesInstanceUID, ds.SeriesDescription = "CT", generate_uid(), "fuzz seed"
    ds.ImagePositionPatient, ds.ImageOrientationPatient = [0, 0, 0], [1, 0, 0, 0, 1, 0]
    ds.PixelSpacing, ds.SliceThickness = [0.5, 0.5], 1
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.Rows, ds.Columns = a.shape[-2], a.shape[-1]
    if frames:
        ds.NumberOfFrames = a.shape[0]
        ds.GridFrameOffsetVector = [float(k) for k in range(a.shape[0])]
        ds.FrameIncrementPointer = 0x3004000C
    ds.BitsAllocated = ds.BitsStored = a.dtype.itemsize * 8
    ds.HighBit = ds.BitsStored - 1
    ds.PixelRepresentation = 1 if signed else 0
    if slope is not None:
        ds.RescaleSlope, ds.RescaleIntercept = slope, -100
    ds.PixelData = a.astype(a.dtype.newbyteorder(">" if big else "<")).tobytes()
    ds.is_little_endian, ds.is_implicit_VR = not big, False
    b = io.BytesIO()
    ds.save_as(b, write_like_original=False)
    return b.getvalue()


def main():
    r = np.random.default_rng(1)
    u16 = r.integers(0, 4000, size=(5, 6), dtype=np.uint16)
    put("corpus", "u8.in", image(r.integers(0, 255, size=(4, 5), dtype=np.uint8)))
    put("corpus", "i16-rescaled.in", image(r.integers(-900, 900, size=(6, 4), dtype=np.int16), True, 2))
    put("corpus", "u16-big.in", image(u16, big=True))
    put("corpus", "u16-frames.in", image(r.integers(0, 4000, size=(3, 4, 5), dtype=np.uint16), frames=True))
    good = image(u16)
    exp = []

    def bad(name, data, code, text):
        put("bad", name, data)
        exp.append(f"{name} {code} {text}")

    bad("cut-pixels.in", good[:-20], "BV_ETRUNCATED", "cut short")
    bad("junk-after-magic.in", good[:132] + bytes(range(256)) * 2, "BV_EFORMAT", "")
    bad("preamble-only.in", good[:132], "BV_EFORMAT", "")
    bad("header-cut.in", good[:300], "BV_EFORMAT", "gave up reading it")
    bad("rgb.in", image(r.integers(0, 255, size=(4, 5), dtype=np.uint8)).replace(b"MONOCHROME2", b"RGB        ")
        .replace(b"\x28\x00\x02\x00US\x02\x00\x01\x00", b"\x28\x00\x02\x00US\x02\x00\x03\x00"),
        "BV_EUNSUPPORTED", "samples per pixel")
    with open(os.path.join(HERE, "bad", "dicom", "EXPECT"), "w") as f:
        f.write("# FILE  CODE  message text (fuzz_replay --expect)\n" + "\n".join(exp) + "\n")


if __name__ == "__main__":
    main()
