import tomllib, json
base = tomllib.load(open('default_scene.toml','rb'))
def val(v):
    if isinstance(v, bool): return 'true' if v else 'false'
    if isinstance(v, str): return json.dumps(v)
    if isinstance(v, list): return '[' + ', '.join(val(x) for x in v) + ']'
    return repr(v)
def dump(d):
    out = []; tables = []
    for k, v in d.items():
        if isinstance(v, dict): tables.append((k, v))
        elif isinstance(v, list) and v and isinstance(v[0], dict): tables.append((k, v))
        else: out.append(f'{k} = {val(v)}')
    def emit(prefix, v):
        if isinstance(v, dict):
            simple = {a: b for a, b in v.items() if not isinstance(b, dict) and not (isinstance(b, list) and b and isinstance(b[0], dict))}
            out.append(f'[{prefix}]')
            for a, b in simple.items(): out.append(f'{a} = {val(b)}')
            for a, b in v.items():
                if a not in simple: emit(f'{prefix}.{a}', b)
        else:
            for item in v:
                out.append(f'[[{prefix}]]')
                for a, b in item.items(): out.append(f'{a} = {val(b)}')
    for k, v in tables: emit(k, v)
    return '\n'.join(out) + '\n'
def scene(name, over, drop=()):
    s = json.loads(json.dumps(base))
    for k in drop: s.pop(k, None)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(s.get(k), dict) and k != 'output': s[k].update(v)
        else: s[k] = v
    s['name'] = name
    open(name + '.toml', 'w').write(dump(s))
scene('field', {
  'lattice': {'size': [40, 40, 28], 'voxel_size': 60.0, 'origin': [-1170.0, -1170.0, 30.0], 'seed': 11},
  'simulation': {'steps': 40, 'write_every': 20},
  'sources': {'bubbles': 6, 'radius': 300.0, 'spread': 500.0, 'heat': 0.5, 'vapor': 0.3},
  'lighting': {'mode': 'converged', 'bands': 2, 'tolerance': 1e-2},
  'camera': {'image': [96, 64]},
  'clouds': [{'name': 'west', 'origin': [-2000.0, 0.0, 30.0]}, {'name': 'east', 'origin': [1500.0, 300.0, 30.0], 'seed': 5, 'size': [32, 32, 24]}],
  'output': {'vdb': [{'path': 'field.vdb', 'grids': ['density', 'sh', 'vapor', 'temperature', 'velocity'], 'half': True}],
             'preview': [{'path': 'field.exr', 'frames': 2}], 'report': {'path': 'field.json'}, 'gltf': {'path': 'field.glb'}}})
scene('partial', {
  'lattice': {'size': [32, 32, 24], 'voxel_size': 80.0, 'origin': [-1240.0, -1240.0, 40.0], 'seed': 3},
  'simulation': {'steps': 30, 'effects': ['advection', 'buoyancy', 'phase_transition', 'vapor_diffusion']},
  'lighting': {'effects': ['direct_sun', 'sky'], 'bands': 4},
  'render': {'interpolation': 'trilinear', 'padding': 1, 'depth': 'linear'},
  'camera': {'image': [80, 48]},
  'output': {'vdb': [{'path': 'partial.vdb', 'grids': ['density', 'sh', 'temperature']}],
             'preview': [{'path': 'partial.png', 'renderer': 'reference'}], 'report': {'path': 'partial.json'}}})
scene('input', {
  'input': {'vdb': 'foreign.vdb'}, 'camera': {'image': [64, 64]},
  'output': {'vdb': [{'path': 'input_lit.vdb', 'grids': ['density', 'sh']}], 'preview': [{'path': 'input.png'}], 'report': {'path': 'input.json'}}})
