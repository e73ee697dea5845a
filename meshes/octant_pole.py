#!/usr/bin/env python3
"""Generate an octant mesh refined at the pole (0, 0, 1), for single-contact studies.

Uniaxial compression along z (`--ratio 0:0:1 --unconfined`) touches only the cap
around the z pole, and the mean contact pressure F/A there is only as good as the
contact edge is resolved: the area counted from the contact points jumps by about a
point's share whenever a ring of them engages. This mesh spends its elements where
that edge travels: size FINE in the surface layer of depth SHELL within the distance
RHO of the pole, growing linearly to SIZE over the further distance GRADE, sideways
and inwards.

The refinement at one pole is not symmetric under every permutation of the axes,
so the fundamental domain of `octant.py` (one sixth) cannot be used. It is symmetric
under the swap of x and y, though, and so is uniaxial loading along z: gmsh meshes
the half H = {x >= y >= 0, z >= 0} of the octant, and its mirror image in the plane
x = y is added, with the nodes of that plane snapped onto it and merged. The mesh is
then exactly invariant under (x, y, z) -> (y, x, z), and triaxfem solves 0:0:1 on it
with half the unknowns (the mirror reduction of `solver::symmetry`). Symmetric
triaxial ratios still see a mesh that is not symmetric in z: use it for 0:0:1. Physical
groups and the MSH 4.1 writer are those of `octant.py`.

Usage:  python3 meshes/octant_pole.py NAME SIZE FINE RHO SHELL GRADE
        e.g. python3 meshes/octant_pole.py zpole 0.1 0.025 0.5 0.1 0.15
"""
import math
import sys

import gmsh

from octant import TET_MIRROR, TOL, MergedNodes, set_mesh_options, write_discrete


def main(argv):
    if len(argv) != 7:
        print(__doc__)
        return 2
    name = argv[1]
    size, fine, rho, shell, grade = (float(a) for a in argv[2:])
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("octant-half")
    occ = gmsh.model.occ
    sphere = occ.addSphere(0, 0, 0, 1.0)
    # The prism over the triangle (0,0), (2,0), (2,2): x >= y >= 0, 0 <= z <= 2.
    p = [occ.addPoint(*c) for c in [(0, 0, 0), (2, 0, 0), (2, 2, 0)]]
    loop = occ.addCurveLoop([occ.addLine(p[0], p[1]), occ.addLine(p[1], p[2]), occ.addLine(p[2], p[0])])
    base = occ.addPlaneSurface([loop])
    prism = [e for e in occ.extrude([(2, base)], 0, 0, 2) if e[0] == 3]
    out, _ = occ.intersect([(3, sphere)], prism)
    occ.synchronize()
    vol = out[0][1]

    def pole_size(dim, tag, x, y, z, lc):
        d = math.sqrt(x * x + y * y + (z - 1.0) ** 2)
        depth = 1.0 - math.sqrt(x * x + y * y + z * z)
        t = min(max((d - rho) / grade, (depth - shell) / grade, 0.0), 1.0)
        return fine + t * (size - fine)

    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.model.mesh.setSizeCallback(pole_size)
    set_mesh_options(2)
    gmsh.model.mesh.generate(3)

    def snap(c):
        x = [v if abs(v) > TOL else 0.0 for v in c]
        if abs(x[0] - x[1]) < TOL:
            x[0] = x[1] = 0.5 * (x[0] + x[1])
        return tuple(x)

    tags, coords, _ = gmsh.model.mesh.getNodes()
    pos = {int(t): snap(coords[3 * i:3 * i + 3]) for i, t in enumerate(tags)}
    _, etags, enodes = gmsh.model.mesh.getElements(3, vol)
    tets = [list(map(int, enodes[0][i * 10:(i + 1) * 10])) for i in range(len(etags[0]))]
    tris = {"y": [], "z": [], "curved": []}
    for dim, tag in gmsh.model.getEntities(2):
        cx, cy, cz = gmsh.model.occ.getCenterOfMass(dim, tag)
        if abs(cy) < 1e-9:
            kind = "y"
        elif abs(cz) < 1e-9:
            kind = "z"
        elif abs(cx - cy) < 1e-9:
            continue  # the internal plane x = y
        else:
            kind = "curved"
        _, ft, fn = gmsh.model.mesh.getElements(2, tag)
        tris[kind] += [list(map(int, fn[0][i * 6:(i + 1) * 6])) for i in range(len(ft[0]))]
    gmsh.model.remove()

    # H and its mirror image (x, y, z) -> (y, x, z); coincident nodes merged.
    nodes = MergedNodes()
    cells = []
    faces = {"symmetry_x": [], "symmetry_y": [], "symmetry_z": [], "curved": []}
    for mirror in (False, True):
        mapped = {t: nodes.id((x[1], x[0], x[2]) if mirror else x) for t, x in pos.items()}
        for tet in tets:
            c = [mapped[t] for t in tet]
            cells.append([c[i] for i in TET_MIRROR[11]] if mirror else c)
        faces["curved"] += [[mapped[t] for t in tri] for tri in tris["curved"]]
        faces["symmetry_z"] += [[mapped[t] for t in tri] for tri in tris["z"]]
        # The face y = 0 of H is the face x = 0 of its mirror image.
        faces["symmetry_x" if mirror else "symmetry_y"] += [[mapped[t] for t in tri] for tri in tris["y"]]

    out = f"octant-{name}.msh"
    write_discrete(out, nodes.xyz, cells, faces, 11, False)
    print(f"{out}: size {size}, fine {fine} within {rho} of (0,0,1) to depth {shell}, grade {grade};"
          f" {len(cells)} tetrahedra, {len(nodes.xyz)} nodes, gmsh {gmsh.__version__}")
    gmsh.finalize()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
