#!/usr/bin/python3
"""vtk_analytic.py RAW XxYxZ TYPE TF.json STEP OUT_JSON - VTK's CPU ray caster
(vtkFixedPointVolumeRayCastMapper) on a volume seen orthographically along -x,
as bench_vtk_analytic.sh renders it with brickrender: the red channel
(colour composited over black) of the centre 11x11 pixels, 0..255, to JSON.
Run under xvfb-run with Debian's python3 (python3-vtk9)."""
import json, math, sys

import vtk

import vtk_common

raw, dims, vtype, tfp, step, out = sys.argv[1:7]
dims = [int(x) for x in dims.split("x")]
step = float(step)
size = 64

reader = vtk_common.read_raw(raw, dims, vtype)
ren, win = vtk_common.scene(reader, tfp, step, 1, size)

# brickrender's orthographic orbit at azimuth 0, elevation 0: looking along -x
# at the centre, view height 2 r 1.02 (r the bounding-sphere radius).
lo = [-0.5] * 3
hi = [d - 0.5 for d in dims]
ctr = [(lo[a] + hi[a]) / 2 for a in range(3)]
r = math.sqrt(sum((hi[a] - lo[a]) ** 2 for a in range(3))) / 2
cam = ren.GetActiveCamera()
cam.ParallelProjectionOn()
cam.SetParallelScale(r * 1.02)
cam.SetFocalPoint(*ctr)
cam.SetPosition(ctr[0] + 2 * r, ctr[1], ctr[2])
cam.SetViewUp(0, 0, 1)
ren.ResetCameraClippingRange()
win.Render()

grab = vtk.vtkWindowToImageFilter()
grab.SetInput(win)
grab.SetInputBufferTypeToRGB()
grab.ReadFrontBufferOff()
grab.Update()
px = grab.GetOutput().GetPointData().GetScalars()
red = []
for y in range(size // 2 - 5, size // 2 + 6):
    for x in range(size // 2 - 5, size // 2 + 6):
        red.append(px.GetComponent(y * size + x, 0))
json.dump({"red": red}, open(out, "w"))
