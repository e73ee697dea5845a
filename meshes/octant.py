#!/usr/bin/env python3
"""Generate the unit-radius sphere octant meshes shipped with triaxfem.

One octant of the unit sphere, x, y, z >= 0, meshed with gmsh tetrahedra.
Physical groups (the names triaxfem's MSH reader expects):

    dim 3  "particle"    the solid
    dim 2  "symmetry_x"  the flat face x = 0   (roller: u_x = 0)
    dim 2  "symmetry_y"  the flat face y = 0   (roller: u_y = 0)
    dim 2  "symmetry_z"  the flat face z = 0   (roller: u_z = 0)
    dim 2  "curved"      the spherical surface (contact candidate for all punches)

Second-order meshes place their mid-edge nodes on the OpenCASCADE geometry, i.e.
on the true sphere (Mesh.SecondOrderLinear = 0).

Usage:  python3 meshes/octant.py NAME SIZE ORDER [--binary]
        e.g. python3 meshes/octant.py coarse 0.125 2
"""
import math
import sys

import gmsh


def main(argv):
    if len(argv) < 4:
        print(__doc__)
        return 2
    name, size, order = argv[1], float(argv[2]), int(argv[3])
    binary = "--binary" in argv[4:]
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("octant")
    # angle1..angle2 is the latitude range, angle3 the longitude range.
    vol = gmsh.model.occ.addSphere(0, 0, 0, 1.0, angle1=0.0, angle2=math.pi / 2,
                                   angle3=math.pi / 2)
    gmsh.model.occ.synchronize()

    groups = {"symmetry_x": [], "symmetry_y": [], "symmetry_z": [], "curved": []}
    for dim, tag in gmsh.model.getEntities(2):
        cx, cy, cz = gmsh.model.occ.getCenterOfMass(dim, tag)
        if abs(cx) < 1e-9:
            groups["symmetry_x"].append(tag)
        elif abs(cy) < 1e-9:
            groups["symmetry_y"].append(tag)
        elif abs(cz) < 1e-9:
            groups["symmetry_z"].append(tag)
        else:
            groups["curved"].append(tag)
    for key, tags in groups.items():
        if len(tags) != 1:
            raise SystemExit(f"expected exactly one surface for {key}, got {tags}")
        gmsh.model.addPhysicalGroup(2, tags, name=key)
    gmsh.model.addPhysicalGroup(3, [vol], name="particle")

    gmsh.option.setNumber("Mesh.MeshSizeMin", size)
    gmsh.option.setNumber("Mesh.MeshSizeMax", size)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.Algorithm3D", 1)  # Delaunay
    gmsh.option.setNumber("Mesh.Optimize", 1)
    gmsh.option.setNumber("Mesh.ElementOrder", order)
    gmsh.option.setNumber("Mesh.SecondOrderLinear", 0)
    gmsh.option.setNumber("Mesh.HighOrderOptimize", 0)
    gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
    gmsh.option.setNumber("Mesh.Binary", 1 if binary else 0)
    gmsh.option.setNumber("Mesh.RandomSeed", 1)
    gmsh.model.mesh.generate(3)

    _, elem_tags, _ = gmsh.model.mesh.getElements(3)
    n_tets = sum(len(t) for t in elem_tags)
    node_tags, _, _ = gmsh.model.mesh.getNodes()
    suffix = "" if order == 2 else f"-tet{4 if order == 1 else 10}"
    suffix += "-binary" if binary else ""
    out = f"octant-{name}{suffix}.msh"
    gmsh.write(out)
    print(f"{out}: size {size}, order {order}, {n_tets} tetrahedra, {len(node_tags)} nodes,"
          f" gmsh {gmsh.__version__}")
    gmsh.finalize()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
