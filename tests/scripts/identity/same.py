import sys, os, re, json, pyopenvdb as vdb, numpy as np
A, B = sys.argv[1:3]
def files(d): return sorted(os.path.relpath(os.path.join(r,f), d) for r,_,fs in os.walk(d) for f in fs)
fa, fb = files(A), files(B)
bad = 0
if fa != fb: print("file lists differ:", set(fa) ^ set(fb)); bad += 1
T = re.compile(r'("?[a-z_]*(time|seconds|_ms|_s|elapsed|per_second)[a-z_]*"?\s*[:=]\s*)[-0-9.e+]+|[0-9.]+ ?(ms|s|µs)\b')
def mask(t): return T.sub(lambda m: (m.group(1) or '') + '#', t)
for f in sorted(set(fa) & set(fb)):
    pa, pb = os.path.join(A,f), os.path.join(B,f)
    if f.endswith('.vdb'):
        ga, ma = vdb.readAll(pa); gb, mb = vdb.readAll(pb)
        ma.pop('uuid', None); mb.pop('uuid', None)
        d = []
        if [g.name for g in ga] != [g.name for g in gb]: d.append('names')
        for x, y in zip(ga, gb):
            mx, my = dict(x.metadata), dict(y.metadata)
            if mx != my: d.append(f'{x.name} meta {set(mx.items()) ^ set(my.items())}')
            if x.evalActiveVoxelBoundingBox() != y.evalActiveVoxelBoundingBox() or x.activeVoxelCount() != y.activeVoxelCount(): d.append(f'{x.name} active')
            else:
                lo, hi = x.evalActiveVoxelBoundingBox()
                shp = tuple(h-l+1 for l,h in zip(lo,hi)) + ((3,) if 'Vec3' in type(x).__name__ else ())
                if all(s > 0 for s in shp[:3]):
                    a = np.zeros(shp, np.float32); b = np.zeros(shp, np.float32)
                    x.copyToArray(a, ijk=lo); y.copyToArray(b, ijk=lo)
                    if not np.array_equal(a, b): d.append(f'{x.name} values maxdiff {np.abs(a-b).max()}')
            if x.transform.voxelSize() != y.transform.voxelSize() or x.transform.indexToWorld((0,0,0)) != y.transform.indexToWorld((0,0,0)): d.append('transform')
        if ma != mb: d.append('file meta')
        if d: print(f, d); bad += 1
    elif f.endswith(('.json', '.stdout', '.stderr', '.log', '.toml')) :
        ta, tb = open(pa, errors='replace').read(), open(pb, errors='replace').read()
        if mask(ta) != mask(tb): print(f, 'text differs'); bad += 1
    else:
        if open(pa,'rb').read() != open(pb,'rb').read(): print(f, 'bytes differ'); bad += 1
print(f'{len(fa)} files, {bad} differ')
