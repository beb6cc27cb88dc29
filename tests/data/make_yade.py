# YADE script making the YADE sample files of tests/data (run: yade -n -x make_yade.py).
# Hertz-Mindlin glass beads (E = 70 GPa, nu = 0.3, mu = 0.3, rho_s = 2500 kg/m3), 150 spheres,
# radii 0.5 mm +- 10 %, periodic cell: isotropic compression to 100 kPa (PeriTriaxController),
# then relaxation at fixed cell with local damping; writes
#   yade_spheres.txt       textExt layout 'id_x_y_z_r_matId' (full precision, wrapped positions)
#                          with the cell hSize and the density as comment lines
#   yade_interactions.txt  one real interaction per line: id1 id2 n fn fs (see loaders/yade.py)
import math

import yade
from yade import pack, utils

O.periodic = True
L = 0.0065
O.cell.hSize = Matrix3(L, 0, 0, 0, L, 0, 0, 0, L)
mat = O.materials.append(FrictMat(young=70e9, poisson=0.3, frictionAngle=math.atan(0.3), density=2500))
sp = pack.SpherePack()
sp.makeCloud(Vector3(0, 0, 0), O.cell.refSize, 0.5e-3, 0.1, 150, periodic=True, seed=7)
O.bodies.append([sphere(c, r, material=mat) for c, r in sp])
O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb()], verletDist=0.05e-3),
    InteractionLoop([Ig2_Sphere_Sphere_ScGeom()], [Ip2_FrictMat_FrictMat_MindlinPhys()],
                    [Law2_ScGeom_MindlinPhys_Mindlin()]),
    PeriTriaxController(goal=(-1e5, -1e5, -1e5), stressMask=7, dynCell=True, maxStrainRate=(20, 20, 20),
                        maxUnbalanced=1e-4, relStressTol=1e-4, doneHook="O.pause()", label="triax"),
    NewtonIntegrator(damping=0.4),
]
O.dt = 0.5 * utils.PWaveTimeStep()
O.run(2000000)
O.wait()
print("compressed: iter", O.iter, "unbalanced", utils.unbalancedForce(), "stress", utils.getStress().trace() / 3)
O.engines = O.engines[:3] + [NewtonIntegrator(damping=0.4)]
O.cell.velGrad = Matrix3.Zero
for k in range(400):
    O.run(2000, True)
    ub = utils.unbalancedForce()
    if ub < 1e-9:
        break
print("relaxed: iter", O.iter, "unbalanced", ub, "stress", utils.getStress().trace() / 3)

h = O.cell.hSize
cell = " ".join(repr(h[a, b]) for a in range(3) for b in range(3))
with open("yade_spheres.txt", "w") as f:
    f.write("#format id_x_y_z_r_matId\n")
    f.write("# yade %s, periodic Hertz-Mindlin packing written by tests/data/make_yade.py\n" % yade.config.version)
    f.write("# hSize %s\n" % cell)
    f.write("# density 2500\n")
    f.write("# units si\n")
    for b in O.bodies:
        if isinstance(b.shape, Sphere):
            p = O.cell.wrap(b.state.pos)
            f.write("%d\t%r\t%r\t%r\t%r\t%d\n" % (b.id, p[0], p[1], p[2], b.shape.radius, b.material.id))
with open("yade_interactions.txt", "w") as f:
    f.write("#format yade_interactions id1_id2_nx_ny_nz_fn_fsx_fsy_fsz\n")
    f.write("# yade %s, interactions of yade_spheres.txt: n = geom.normal, fn = phys.normalForce.n, fs = phys.shearForce\n" % yade.config.version)
    f.write("# hSize %s\n" % cell)
    f.write("# units si\n")
    for i in O.interactions:
        if not i.isReal:
            continue
        n = i.geom.normal
        fn = i.phys.normalForce.dot(n)
        fs = i.phys.shearForce
        f.write("%d\t%d\t%r\t%r\t%r\t%r\t%r\t%r\t%r\n" % (i.id1, i.id2, n[0], n[1], n[2], fn, fs[0], fs[1], fs[2]))
print("wrote", len(O.bodies), "spheres and", sum(1 for i in O.interactions if i.isReal), "interactions")
