// read_zarr.mjs OUT.zarr DIR - reads an OME-Zarr multiscale image with
// zarrita (an independent reader: npm's, not the writer's library) and
// writes each level's whole array to DIR/<path>.raw (little-endian, C
// order); prints the multiscales metadata and each array's shape, chunks
// and data type as JSON.
import * as fs from "node:fs";
import * as path from "node:path";
import * as zarr from "zarrita";
import { FileSystemStore } from "@zarrita/storage";

const [src, dir] = process.argv.slice(2);
const root = await zarr.open(new FileSystemStore(src), { kind: "group" });
const ms = root.attrs.multiscales[0];
const arrays = [];
for (const ds of ms.datasets) {
  const arr = await zarr.open(root.resolve(ds.path), { kind: "array" });
  const { data, shape } = await zarr.get(arr);
  fs.writeFileSync(path.join(dir, `${ds.path}.raw`), Buffer.from(data.buffer, data.byteOffset, data.byteLength));
  arrays.push({ path: ds.path, shape, chunks: arr.chunks, dtype: arr.dtype });
}
console.log(JSON.stringify({ multiscales: ms, arrays }));
