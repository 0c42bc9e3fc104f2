#!/usr/bin/env bash
# test_brickrender_cli.sh BRICKTOOL BRICKRENDER - brickrender on good input
# writes a PNG, a float image and stats; on bad input (missing or damaged
# store, malformed transfer function or scene, bad flags) it exits 2 with a
# message naming the problem and writes no output.
set -u
BT=$1 BR=$2
W=$(mktemp -d "${TMPDIR:-/tmp}/bvbr.XXXXXX")
trap 'rm -rf "$W"' EXIT
passes=0 fails=0
ok() { passes=$((passes+1)); }
bad() { echo "FAIL: $*"; fails=$((fails+1)); }
"$BT" gen sphere --dims 40x40x40 -o "$W/s.raw" && "$BT" build "$W/s.raw" --dims 40x40x40 --type u8 --brick 16 --quiet -o "$W/s.bv" || exit 1

"$BR" "$W/s.bv" -o "$W/ok.png" --width 64 --height 48 --float "$W/ok.npy" --stats "$W/ok.json" --quiet \
  && [ -s "$W/ok.png" ] && [ -s "$W/ok.npy" ] && grep -q '"load_imbalance"' "$W/ok.json" && ok || bad "good render"
head -c 8 "$W/ok.png" | od -An -tx1 | grep -q "89 50 4e 47 0d 0a 1a 0a" && ok || bad "PNG signature"
# Each rank's CPU time in tiles and when its last tile ended, and the imbalances from them.
python3 - "$W/ok.json" <<'PY' && ok || bad "stats: cpu_s, tiles_end_s and the imbalances"
import json, sys
f = json.load(open(sys.argv[1]))["frames"][0]
r = f["ranks"][0]
assert r["tiles"] > 0 and r["cpu_s"] > 0, r
assert 0 < r["tiles_end_s"] <= r["render_s"], r
for k in ("load_imbalance", "load_imbalance_cpu", "load_imbalance_end"):
    assert f[k] == 1.0, (k, f[k])  # one rank: the largest is the mean
PY
printf '{"width": 32, "height": 32, "mode": "iso", "iso": 100, "tf": {"colors": [[0,1,1,1]], "opacity": [[0,0],[255,1]]}}' > "$W/scene.json"
"$BR" "$W/s.bv" -o "$W/sc.png" --scene "$W/scene.json" --quiet && [ -s "$W/sc.png" ] && ok || bad "scene file"
# Presets and knobs: a scene's preset, then its fields, then flags.
printf '{"width": 24, "height": 24, "quality": "exact", "step": 0.5, "jitter": 1, "seed": 3, "precision": "double"}' > "$W/q.json"
"$BR" "$W/s.bv" -o "$W/q.png" --scene "$W/q.json" --quiet && [ -s "$W/q.png" ] && ok || bad "scene with quality"
"$BR" "$W/s.bv" -o "$W/q2.png" --quality=fast --interp cubic --width 24 --height 24 --quiet && [ -s "$W/q2.png" ] && ok || bad "--quality=fast"
"$BR" "$W/s.bv" -o "$W/j1.png" --jitter 1 --seed 9 --step 2 --width 24 --height 24 --float "$W/j1.npy" --quiet &&
  "$BR" "$W/s.bv" -o "$W/j2.png" --jitter 1 --seed 9 --step 2 --width 24 --height 24 --float "$W/j2.npy" --threads 1 --quiet &&
  cmp -s "$W/j1.npy" "$W/j2.npy" && ok || bad "jitter reproducible from its seed"
"$BR" "$W/s.bv" -o "$W/ns.png" --width 64 --height 48 --float "$W/ns.npy" --no-share-node --quiet &&
  cmp -s "$W/ok.npy" "$W/ns.npy" && ok || bad "--no-share-node: the same picture"
printf '{"quality": "best"}' > "$W/badq.json"
printf '{"jitter": 3}' > "$W/badj.json"

refuse() { # NEEDLE ARGS...: exit 2, message holds NEEDLE, no out.png
  local needle=$1; shift
  out=$("$BR" "$@" 2>&1); rc=$?
  if [ $rc -ne 2 ] || ! grep -q -- "$needle" <<< "$out" || [ -e "$W/out.png" ]; then
    bad "brickrender $* -> exit $rc, '$out' (want 2 and '$needle')"
  else ok; fi
}
printf '{"colors": [[0, 1, 1]], "opacity": [[0, 0]]}' > "$W/badtf.json"
printf '{"colors": [[10,1,1,1],[0,1,1,1]], "opacity": [[0,0]]}' > "$W/unsorted.json"
printf 'not json' > "$W/junk.json"
printf '{"widht": 10}' > "$W/typo.json"
head -c 5000 "$W/s.bv" > "$W/short.bv"
refuse "cannot open" "$W/missing.bv" -o "$W/out.png"
refuse "truncated" "$W/short.bv" -o "$W/out.png"
refuse "not a brick file" "$W/s.raw" -o "$W/out.png"
refuse "each colour is" "$W/s.bv" -o "$W/out.png" --tf "$W/badtf.json"
refuse "ascending" "$W/s.bv" -o "$W/out.png" --tf "$W/unsorted.json"
refuse "not valid JSON" "$W/s.bv" -o "$W/out.png" --tf "$W/junk.json"
refuse "unknown scene field 'widht'" "$W/s.bv" -o "$W/out.png" --scene "$W/typo.json"
refuse "--mode 'volume'" "$W/s.bv" -o "$W/out.png" --mode volume
refuse "--step 0" "$W/s.bv" -o "$W/out.png" --step 0
refuse "--ert 2" "$W/s.bv" -o "$W/out.png" --ert 2
refuse "--width 1e12: expected .1, 16384." "$W/s.bv" -o "$W/out.png" --width 1e12
refuse "--fov 179: expected (0, 179)" "$W/s.bv" -o "$W/out.png" --fov 179
refuse "--tile 2.5: expected an integer" "$W/s.bv" -o "$W/out.png" --tile 2.5
refuse "unknown option '--frobnicate'" "$W/s.bv" -o "$W/out.png" --frobnicate
refuse "needs a value" "$W/s.bv" -o "$W/out.png" --width
refuse "-o OUT.png is required" "$W/s.bv"
refuse "--quality 'best'" "$W/s.bv" -o "$W/out.png" --quality best
refuse "quality 'best'" "$W/s.bv" -o "$W/out.png" --scene "$W/badq.json"
refuse "field 'jitter' = 3 out of range" "$W/s.bv" -o "$W/out.png" --scene "$W/badj.json"
printf '{"width": 1e12}' > "$W/bigw.json"
printf '{"width": "wide"}' > "$W/strw.json"
refuse "field 'width' = 1e+12 out of range" "$W/s.bv" -o "$W/out.png" --scene "$W/bigw.json"
refuse "field 'width' must be a number" "$W/s.bv" -o "$W/out.png" --scene "$W/strw.json"
refuse "--jitter 2" "$W/s.bv" -o "$W/out.png" --jitter 2
refuse "--precision 'half'" "$W/s.bv" -o "$W/out.png" --precision half
refuse "--interp 'spline'" "$W/s.bv" -o "$W/out.png" --interp spline
refuse "--seed -1: expected .0," "$W/s.bv" -o "$W/out.png" --seed -1
refuse "cannot create output" "$W/s.bv" -o /nonexistent-dir/out.png
refuse "--simd 'avx9': expected auto, avx2 or off" "$W/s.bv" -o "$W/out.png" --simd avx9
printf '{"simd": "sse"}' > "$W/bads.json"
refuse "simd 'sse': expected auto, avx2 or off" "$W/s.bv" -o "$W/out.png" --scene "$W/bads.json"
refuse "--clip-box '1,2,3': field 'clip_box' must be an array of 6 numbers" "$W/s.bv" -o "$W/out.png" --clip-box 1,2,3
refuse "normal is zero" "$W/s.bv" -o "$W/out.png" --clip-plane 0,0,0,4
refuse "--clip-box '5,0,0,1,9,9': field 'clip_box': x0 > x1" "$W/s.bv" -o "$W/out.png" --clip-box 5,0,0,1,9,9
printf '{"clip_planes": [[1, 0, 0]]}' > "$W/badclip.json"
refuse "each of 'clip_planes'" "$W/s.bv" -o "$W/out.png" --scene "$W/badclip.json"
printf '{"width": 40, "height": 30, "clip_box": [2, 0, 0, 30, 40, 40], "clip_planes": [[1, 1, 0, 50], [0, 0, -1, -4]]}' > "$W/clip.json"
"$BR" "$W/s.bv" -o "$W/c1.png" --width 40 --height 30 --clip-box 2,0,0,30,40,40 --clip-plane 1,1,0,50 \
  --clip-plane 0,0,-1,-4 --float "$W/c1.npy" --quiet &&
  "$BR" "$W/s.bv" -o "$W/c2.png" --scene "$W/clip.json" --float "$W/c2.npy" --quiet &&
  "$BR" "$W/s.bv" -o "$W/c3.png" --width 40 --height 30 --float "$W/c3.npy" --quiet &&
  cmp -s "$W/c1.npy" "$W/c2.npy" && ! cmp -s "$W/c1.npy" "$W/c3.npy" && ok || bad "clipping: flags and scene file agree, and clip"
refuse "--iso '10,x': expected values V or V:OPACITY" "$W/s.bv" -o "$W/out.png" --iso 10,x
refuse "--iso '10:2,20': expected values V or V:OPACITY" "$W/s.bv" -o "$W/out.png" --iso 10:2,20
printf '{"isos": [{"value": 50, "opacity": 2}]}' > "$W/badop.json"
refuse "'isos' opacity must lie in" "$W/s.bv" -o "$W/out.png" --scene "$W/badop.json"
printf '{"isos": [{"value": 50, "colour": [1, 0, 0]}]}' > "$W/badiso.json"
refuse "unknown field 'colour' in 'isos'" "$W/s.bv" -o "$W/out.png" --scene "$W/badiso.json"
printf '{"width": 40, "height": 30, "isos": [{"value": 60, "opacity": 0.4}, {"value": 150}]}' > "$W/isos.json"
"$BR" "$W/s.bv" -o "$W/i1.png" --width 40 --height 30 --iso 60:0.4,150 --float "$W/i1.npy" --quiet &&
  "$BR" "$W/s.bv" -o "$W/i2.png" --scene "$W/isos.json" --float "$W/i2.npy" --quiet &&
  cmp -s "$W/i1.npy" "$W/i2.npy" && ok || bad "several isos: flags and scene file agree"
# The same scene through flags and through a scene file: the same pixels.
printf '{"width": 40, "height": 30, "simd": "avx2", "step": 0.5, "mode": "mip", "azimuth": 70}' > "$W/same.json"
"$BR" "$W/s.bv" -o "$W/f1.png" --width 40 --height 30 --simd avx2 --step 0.5 --mode mip --azimuth 70 --float "$W/f1.npy" --quiet &&
  "$BR" "$W/s.bv" -o "$W/f2.png" --scene "$W/same.json" --float "$W/f2.npy" --quiet &&
  cmp -s "$W/f1.npy" "$W/f2.npy" && ok || bad "flags and scene file give the same picture"
# Levels of detail: "auto" (the default) or a level, and lod_pixels, from a
# flag or a scene file alike; at a size where each voxel spans over a pixel,
# auto samples level 0: the picture --lod 0 gives; with large voxels allowed,
# a coarser one (another picture); a level the file lacks, or a bad value,
# is refused.
"$BT" build "$W/s.raw" --dims 40x40x40 --type u8 --brick 16 --levels auto --quiet -o "$W/lv.bv" || bad "build with levels"
"$BR" "$W/lv.bv" -o "$W/l0.png" --width 64 --height 64 --lod 0 --float "$W/l0.npy" --quiet &&
  "$BR" "$W/lv.bv" -o "$W/la.png" --width 64 --height 64 --float "$W/la.npy" --quiet &&
  "$BR" "$W/lv.bv" -o "$W/lb.png" --width 64 --height 64 --lod auto --lod-pixels 8 --float "$W/lb.npy" --stats "$W/lb.json" --quiet &&
  cmp -s "$W/l0.npy" "$W/la.npy" && ! cmp -s "$W/l0.npy" "$W/lb.npy" &&
  grep -q '"bricks_at_level":[[:space:]]*\[0' "$W/lb.json" && ok || bad "lod auto: level 0 where voxels are large on screen, coarser when allowed"
printf '{"width": 64, "height": 64, "lod": "auto", "lod_pixels": 8}' > "$W/lod.json"
"$BR" "$W/lv.bv" -o "$W/lc.png" --scene "$W/lod.json" --float "$W/lc.npy" --quiet &&
  cmp -s "$W/lb.npy" "$W/lc.npy" && ok || bad "lod: flags and scene file agree"
refuse "level of detail 7" "$W/lv.bv" -o "$W/out.png" --lod 7
refuse "lod 'coarse': expected auto or an integer in \[0, 15\]" "$W/lv.bv" -o "$W/out.png" --lod coarse
printf '{"lod": "fine"}' > "$W/badlod.json"
refuse "lod 'fine': expected auto or an integer in \[0, 15\]" "$W/lv.bv" -o "$W/out.png" --scene "$W/badlod.json"
refuse "lod-pixels -1: expected \[0" "$W/lv.bv" -o "$W/out.png" --lod-pixels -1
refuse "time 1: the store holds one time step" "$W/s.bv" -o "$W/out.png" --time 1
refuse "unknown option .--no-such-flag." "$W/s.bv" -o "$W/out.png" --no-such-flag
echo "$passes passed, $fails failed"
[ "$fails" -eq 0 ]
