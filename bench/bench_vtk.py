#!/usr/bin/python3
"""bench_vtk.py RAW XxYxZ OUT_JSON SIZE FRAMES TF.json [sx,sy,sz] [shade] - VTK's CPU ray caster
(vtkFixedPointVolumeRayCastMapper, 2 threads) on the same volume, image size,
camera and transfer function as brickrender in bench_vtk.sh: median seconds
per frame over a rotation of FRAMES frames at 5 degrees (frame 0 excluded).
Run under xvfb-run with Debian's python3 (python3-vtk9, or the VTK python3-paraview
brings, measured to run this unchanged)."""
import json, sys, time

import vtk_common

raw, out = sys.argv[1], sys.argv[3]
dims = [int(x) for x in sys.argv[2].split("x")]
sp = [float(x) for x in sys.argv[7].split(",")] if len(sys.argv) > 7 else [1.0, 1.0, 1.0]
size = int(sys.argv[4]) if len(sys.argv) > 4 else 512
frames = int(sys.argv[5]) if len(sys.argv) > 5 else 72

reader = vtk_common.read_raw(raw, dims, "u8", sp)
# brickrender's step 1 and opacity unit: one smallest voxel spacing
ren, win = vtk_common.scene(reader, sys.argv[6], min(sp), 2, size, min(sp),
                            shade=len(sys.argv) > 8 and sys.argv[8] == "shade")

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
