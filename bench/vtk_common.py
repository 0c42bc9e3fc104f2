"""vtk_common.py - the VTK side shared by bench_vtk.py and vtk_analytic.py:
a raw volume read with VTK's own reader, and the same transfer function,
opacity unit, interpolation and sample distance as brickrender, on VTK's CPU
ray caster (vtkFixedPointVolumeRayCastMapper) in an offscreen window."""
import json

import vtk


def read_raw(raw, dims, vtype="u8", spacing=(1.0, 1.0, 1.0)):
    reader = vtk.vtkImageReader2()
    reader.SetFileName(raw)
    reader.SetFileDimensionality(3)
    if vtype == "f32":
        reader.SetDataScalarTypeToFloat()
    else:
        reader.SetDataScalarTypeToUnsignedChar()
    reader.SetDataByteOrderToLittleEndian()
    reader.SetDataExtent(0, dims[0] - 1, 0, dims[1] - 1, 0, dims[2] - 1)
    reader.SetDataSpacing(*spacing)
    reader.SetDataOrigin(0, 0, 0)
    reader.Update()
    return reader


def scene(reader, tf_path, step, threads, size, unit=1.0, shade=False):
    """Renderer and window showing the volume with brickrender's transfer
    function: sample distance step and opacity per length unit, both in world
    units (brickrender's unit is the smallest voxel spacing)."""
    tf = json.load(open(tf_path))
    color = vtk.vtkColorTransferFunction()
    opacity = vtk.vtkPiecewiseFunction()
    for x, r, g, b in tf["colors"]:
        color.AddRGBPoint(x, r, g, b)
    for x, a in tf["opacity"]:
        opacity.AddPoint(x, a)
    prop = vtk.vtkVolumeProperty()
    prop.SetColor(color)
    prop.SetScalarOpacity(opacity)
    prop.SetScalarOpacityUnitDistance(unit)
    prop.SetInterpolationTypeToLinear()
    if shade:  # VTK's defaults: ambient 0.1, diffuse 0.7, specular 0.2, power 10, a headlight
        prop.ShadeOn()
    else:
        prop.ShadeOff()
    mapper = vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputConnection(reader.GetOutputPort())
    mapper.SetSampleDistance(step)
    mapper.SetAutoAdjustSampleDistances(0)
    mapper.SetNumberOfThreads(threads)
    volume = vtk.vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)
    ren = vtk.vtkRenderer()
    ren.AddVolume(volume)
    ren.SetBackground(0, 0, 0)
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.AddRenderer(ren)
    win.SetSize(size, size)
    return ren, win
