import pyopenvdb as vdb, numpy as np
n=24; x,y,z=np.meshgrid(*(np.arange(n),)*3, indexing='ij')
d=np.clip(1-np.sqrt((x-12)**2+(y-11)**2+(z-12)**2)/9.0,0,None).astype(np.float32)*2.0
g=vdb.FloatGrid(); g.copyFromArray(d); g.name="density"; g.transform=vdb.createLinearTransform(voxelSize=0.1)
g.gridClass=vdb.GridClass.FOG_VOLUME
t=vdb.FloatGrid(); t.copyFromArray((d*300).astype(np.float32)); t.name="temperature"; t.transform=vdb.createLinearTransform(voxelSize=0.1)
vdb.write("foreign.vdb", grids=[g,t])
