"""brickvol's reader for ParaView (5.11's Python plugins): File > Load
Plugin, or in pvpython / pvbatch

    from brickvol.paraview_load import load; load(globals())   # see paraview_load.py
    r = BrickvolReader(FileName="ct.bv", Level=-1)

gives vtkImageData with the file's spacing and origin (level l: its own,
2^l times coarser), one point array named "values" of the file's type, and
its range. Level -1 (the default) picks the finest level that fits in
MemoryLimitMiB (512); the memory the chosen level takes is shown in
LevelMemoryMiB. The reader produces exactly the extent the pipeline asks for
(a clip, a slice, or each rank's piece under pvbatch) and reads only the
bricks that extent overlaps; BricksRead reports how many the last update
read."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402
from paraview.util.vtkAlgorithm import (VTKPythonAlgorithmBase, smdomain, smhint,  # noqa: E402
                                        smproperty, smproxy)
from vtkmodules.util import numpy_support  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkImageData  # noqa: E402
from vtkmodules.vtkCommonExecutionModel import vtkAlgorithm, vtkStreamingDemandDrivenPipeline  # noqa: E402

import brickvol  # noqa: E402


def choose_level(f, level, limit_mib):
    """The level asked for, or (level < 0) the finest whose voxels fit in limit_mib."""
    if level >= 0:
        return min(level, f.levels - 1)
    for l in range(f.levels):
        lv = f.level(l)
        if int(np.prod(lv.shape)) * lv.dtype.itemsize <= limit_mib * 2**20:
            return l
    return f.levels - 1


@smproxy.reader(name="BrickvolReader", label="Brickvol Reader", extensions="bv",
                file_description="brickvol brick files")
class BrickvolReader(VTKPythonAlgorithmBase):
    def __init__(self):
        VTKPythonAlgorithmBase.__init__(self, nInputPorts=0, nOutputPorts=1, outputType="vtkImageData")
        self._path, self._file, self._level, self._limit = None, None, -1, 512.0
        self._bricks_read = 0

    def _open(self):
        if self._file is None and self._path:
            self._file = brickvol.open(self._path)
        return self._file

    def _lv(self):
        f = self._open()
        return f.level(choose_level(f, self._level, self._limit))

    @smproperty.stringvector(name="FileName")
    @smdomain.filelist()
    @smhint.filechooser(extensions="bv", file_description="brickvol brick files")
    def SetFileName(self, name):
        if name != self._path:
            if self._file is not None:
                self._file.close()
            self._path, self._file = name, None
            self.Modified()

    @smproperty.intvector(name="Level", default_values=-1)
    def SetLevel(self, level):
        if level != self._level:
            self._level = int(level)
            self.Modified()

    @smproperty.doublevector(name="MemoryLimitMiB", default_values=512.0)
    def SetMemoryLimitMiB(self, mib):
        if mib != self._limit:
            self._limit = float(mib)
            self.Modified()

    @smproperty.doublevector(name="LevelMemoryMiB", information_only="1")
    def GetLevelMemoryMiB(self):
        if not self._path:
            return 0.0
        lv = self._lv()
        return int(np.prod(lv.shape)) * lv.dtype.itemsize / 2**20

    @smproperty.intvector(name="BricksRead", information_only="1")
    def GetBricksRead(self):
        return self._bricks_read

    def RequestInformation(self, request, inInfoVec, outInfoVec):
        lv = self._lv()
        nx, ny, nz = lv.dims
        info = outInfoVec.GetInformationObject(0)
        info.Set(vtkStreamingDemandDrivenPipeline.WHOLE_EXTENT(), 0, nx - 1, 0, ny - 1, 0, nz - 1)
        info.Set(vtkDataObject.SPACING(), *lv.spacing)
        info.Set(vtkDataObject.ORIGIN(), *lv.origin)
        info.Set(vtkAlgorithm.CAN_PRODUCE_SUB_EXTENT(), 1)
        return 1

    def RequestData(self, request, inInfoVec, outInfoVec):
        lv = self._lv()
        info = outInfoVec.GetInformationObject(0)
        e = info.Get(vtkStreamingDemandDrivenPipeline.UPDATE_EXTENT())
        out = vtkImageData.GetData(outInfoVec, 0)
        out.SetExtent(e)
        out.SetSpacing(*lv.spacing)
        out.SetOrigin(*lv.origin)
        x0, x1, y0, y1, z0, z1 = e[0], e[1] + 1, e[2], e[3] + 1, e[4], e[5] + 1
        B = lv.brick_size
        self._bricks_read = (((x1 - 1) // B - x0 // B + 1) * ((y1 - 1) // B - y0 // B + 1)
                             * ((z1 - 1) // B - z0 // B + 1)) if x1 > x0 and y1 > y0 and z1 > z0 else 0
        vals = lv.read_region(x0, x1, y0, y1, z0, z1)  # (z, y, x): x fastest, as VTK
        arr = numpy_support.numpy_to_vtk(np.ascontiguousarray(vals).ravel(), deep=1)
        arr.SetName("values")
        out.GetPointData().SetScalars(arr)
        return 1
