#!/usr/bin/python3
"""bench_vtk.py RAW XxYxZ OUT_JSON SIZE FRAMES TF.json [sx,sy,sz] - VTK's CPU ray caster
(vtkFixedPointVolumeRayCastMapper, 2 threads) on the same volume, image size,
camera and transfer function as brickrender in bench_vtk.sh: median seconds
per frame over a rotation of FRAMES frames at 5 degrees (frame 0 excluded).
Run under xvfb-run with Debian's python3 (python3-vtk9)."""
import json, sys, time

import vtk

raw, out = sys.argv[1], sys.argv[3]
dims = [int(x) for x in sys.argv[2].split("x")]
sp = [float(x) for x in sys.argv[7].split(",")] if len(sys.argv) > 7 else [1.0, 1.0, 1.0]
size = int(sys.argv[4]) if len(sys.argv) > 4 else 512
frames = int(sys.argv[5]) if len(sys.argv) > 5 else 72

reader = vtk.vtkImageReader2()
reader.SetFileName(raw)
reader.SetFileDimensionality(3)
reader.SetDataScalarTypeToUnsignedChar()
reader.SetDataExtent(0, dims[0] - 1, 0, dims[1] - 1, 0, dims[2] - 1)
reader.SetDataSpacing(*sp)
reader.SetDataOrigin(0, 0, 0)
reader.Update()

tf = json.load(open(sys.argv[6])) if len(sys.argv) > 6 else None
color = vtk.vtkColorTransferFunction()
opacity = vtk.vtkPiecewiseFunction()
for x, r, g, b in tf["colors"]:
    color.AddRGBPoint(x, r, g, b)
for x, a in tf["opacity"]:
    opacity.AddPoint(x, a)

prop = vtk.vtkVolumeProperty()
prop.SetColor(color)
prop.SetScalarOpacity(opacity)
prop.SetScalarOpacityUnitDistance(1.0)  # opacity per voxel of length, as brickrender
prop.SetInterpolationTypeToLinear()
prop.ShadeOff()

mapper = vtk.vtkFixedPointVolumeRayCastMapper()
mapper.SetInputConnection(reader.GetOutputPort())
mapper.SetSampleDistance(1.0)
mapper.SetAutoAdjustSampleDistances(0)
mapper.SetNumberOfThreads(2)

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

# The same orbit as brickrender: azimuth 30, elevation 30 about z, 30 degree
# field of view, distance framing the bounding sphere.
import math
lo = [-0.5 * sp[a] for a in range(3)]
hi = [(dims[a] - 0.5) * sp[a] for a in range(3)]
ctr = [(lo[a] + hi[a]) / 2 for a in range(3)]
r = math.sqrt(sum((hi[a] - lo[a]) ** 2 for a in range(3))) / 2
dist = r / math.sin(math.radians(15)) * 1.02
cam = ren.GetActiveCamera()
cam.SetViewAngle(30)
cam.SetFocalPoint(*ctr)
cam.SetViewUp(0, 0, 1)
times = []
for f in range(frames):
    az = math.radians(30 + 5 * f)
    el = math.radians(30)
    cam.SetPosition(ctr[0] + dist * math.cos(el) * math.cos(az),
                    ctr[1] + dist * math.cos(el) * math.sin(az), ctr[2] + dist * math.sin(el))
    ren.ResetCameraClippingRange()
    t = time.perf_counter()
    win.Render()
    times.append(time.perf_counter() - t)
body = sorted(times[1:]) or times
json.dump({"median_s": body[len(body) // 2], "frame0_s": times[0], "frames": frames}, open(out, "w"))
