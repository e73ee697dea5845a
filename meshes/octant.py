#!/usr/bin/env python3
"""Generate the unit-radius sphere octant meshes shipped with triaxfem.

The octant x, y, z >= 0 of the unit sphere is assembled from six copies of its
fundamental domain S = {x >= y >= z >= 0, |x| <= 1} under the permutations of the
coordinates. gmsh meshes S once; the copies are mirror images of it, so the octant
mesh is exactly symmetric under every permutation of x, y, z. A symmetric loading
ratio (5:5:5, 5:5:c, 5:b:b) then gives equal punch forces to round-off, as the
physics says, instead of differing by the mesh's own asymmetry.

Nodes on the internal planes x = y and y = z are snapped onto them and merged, so
the copies are conforming. Physical groups (the names triaxfem's reader expects):

    dim 3  "particle"    the solid
    dim 2  "symmetry_x"  the flat face x = 0   (roller: u_x = 0)
    dim 2  "symmetry_y"  the flat face y = 0   (roller: u_y = 0)
    dim 2  "symmetry_z"  the flat face z = 0   (roller: u_z = 0)
    dim 2  "curved"      the spherical surface (contact candidate for all punches)

Second-order nodes of S are placed on the OpenCASCADE geometry
(Mesh.SecondOrderLinear = 0), i.e. on the true sphere; permutations keep them there.

Graded meshes (`--graded FINE ANGLE SHELL DEPTH`): size FINE at the three poles,
growing linearly with the polar angle from the nearest pole to SIZE at ANGLE
(radians), and inwards from the surface layer of depth SHELL to SIZE over the
further depth DEPTH. Contact patches grow from the poles, so the patch edge is
finest where the patches are small (early strains, the lightly loaded punches of
5:b:b) and still below SIZE where they are large. The size field is evaluated on S
only (whose pole is (1, 0, 0)), so the permuted copies carry it to every pole and
the mesh stays exactly symmetric.

Usage:  python3 meshes/octant.py NAME SIZE ORDER [--binary] [--graded FINE ANGLE SHELL DEPTH]
        e.g. python3 meshes/octant.py coarse 0.125 2
             python3 meshes/octant.py graded 0.1 2 --graded 0.035 1.2 0.05 0.15
"""
import itertools
import math
import sys

import gmsh

# gmsh Tet10 order: corners 0-3, then edges (0,1) (1,2) (2,0) (3,0) (3,2) (3,1).
# Mirroring a cell (swapping corners 1 and 2) keeps it positively oriented with:
TET_MIRROR = {4: [0, 2, 1, 3], 11: [0, 2, 1, 3, 6, 5, 4, 7, 9, 8]}
TRI_TYPE = {4: 2, 11: 9}
TOL = 1e-9


def fundamental_domain():
    """The cone x >= y >= z >= 0 (apex at the origin) cut by the unit sphere."""
    occ = gmsh.model.occ
    sphere = occ.addSphere(0, 0, 0, 1.0)
    p = [occ.addPoint(*c) for c in [(0, 0, 0), (2, 0, 0), (2, 2, 0), (2, 2, 2)]]
    lines = {}

    def line(a, b):
        key = tuple(sorted((a, b)))
        if key not in lines:
            lines[key] = occ.addLine(p[a], p[b])
        tag = lines[key]
        return tag if (a, b) == key else -tag

    faces = []
    for tri in [(0, 1, 2), (0, 2, 3), (0, 3, 1), (1, 3, 2)]:
        loop = occ.addCurveLoop([line(tri[0], tri[1]), line(tri[1], tri[2]), line(tri[2], tri[0])])
        faces.append(occ.addPlaneSurface([loop]))
    cone = occ.addVolume([occ.addSurfaceLoop(faces)])
    out, _ = occ.intersect([(3, sphere)], [(3, cone)])
    occ.synchronize()
    return out[0][1]


def snap(x):
    x = list(x)
    if abs(x[2]) < TOL:
        x[2] = 0.0
    if abs(x[1] - x[2]) < TOL:
        x[1] = x[2] = 0.5 * (x[1] + x[2])
    if abs(x[0] - x[1]) < TOL:
        x[0] = x[1] = 0.5 * (x[0] + x[1])
    return tuple(x)


class MergedNodes:
    """Nodes merged by their exact coordinates: `id(x)` is the 1-based index of x,
    a new one the first time x is seen; `xyz` lists them in that order."""

    def __init__(self):
        self.xyz = []
        self._ids = {}

    def id(self, x):
        if x not in self._ids:
            self._ids[x] = len(self.xyz) + 1
            self.xyz.append(x)
        return self._ids[x]


def set_mesh_options(order):
    """The meshing options every shipped mesh is made with: Delaunay 3D, optimised,
    elements of `order` with their high-order nodes on the geometry, a fixed seed."""
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.Algorithm3D", 1)  # Delaunay
    gmsh.option.setNumber("Mesh.Optimize", 1)
    gmsh.option.setNumber("Mesh.ElementOrder", order)
    gmsh.option.setNumber("Mesh.SecondOrderLinear", 0)
    gmsh.option.setNumber("Mesh.HighOrderOptimize", 0)
    gmsh.option.setNumber("Mesh.RandomSeed", 1)


def write_discrete(out, node_xyz, cells, faces, tet_type, binary):
    """Write nodes, cells and the named boundary faces through gmsh's own MSH 4.1
    writer, as discrete entities with the physical groups triaxfem's reader expects."""
    gmsh.model.add("octant")
    gmsh.model.addDiscreteEntity(3, 1)
    surf_tags = {}
    for i, key in enumerate(["symmetry_x", "symmetry_y", "symmetry_z", "curved"]):
        surf_tags[key] = i + 1
        gmsh.model.addDiscreteEntity(2, i + 1)
    flat = [v for x in node_xyz for v in x]
    gmsh.model.mesh.addNodes(3, 1, list(range(1, len(node_xyz) + 1)), flat)
    etag = 1
    for key, tris in faces.items():
        gmsh.model.mesh.addElementsByType(surf_tags[key], TRI_TYPE[tet_type],
                                          list(range(etag, etag + len(tris))), [n for t in tris for n in t])
        etag += len(tris)
    gmsh.model.mesh.addElementsByType(1, tet_type, list(range(etag, etag + len(cells))),
                                      [n for c in cells for n in c])
    for key, tag in surf_tags.items():
        gmsh.model.addPhysicalGroup(2, [tag], name=key)
    gmsh.model.addPhysicalGroup(3, [1], name="particle")
    gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
    gmsh.option.setNumber("Mesh.Binary", 1 if binary else 0)
    gmsh.write(out)


def main(argv):
    if len(argv) < 4:
        print(__doc__)
        return 2
    name, size, order = argv[1], float(argv[2]), int(argv[3])
    binary = "--binary" in argv[4:]
    graded = None
    if "--graded" in argv[4:]:
        at = argv.index("--graded")
        try:
            fine, angle, shell, depth = (float(a) for a in argv[at + 1:at + 5])
        except ValueError:
            print("--graded needs four numbers: FINE ANGLE SHELL DEPTH", file=sys.stderr)
            return 2
        if not (0.0 < fine <= size and angle > 0.0 and shell >= 0.0 and depth > 0.0):
            print("--graded: need 0 < FINE <= SIZE, ANGLE > 0, SHELL >= 0, DEPTH > 0", file=sys.stderr)
            return 2
        graded = (fine, angle, shell, depth)
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("octant-fundamental")
    vol = fundamental_domain()
    if graded is None:
        gmsh.option.setNumber("Mesh.MeshSizeMin", size)
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
    else:
        fine, angle, shell, depth_grade = graded

        def cap_size(dim, tag, x, y, z, lc):
            r = math.sqrt(x * x + y * y + z * z)
            polar = math.acos(min(x / r, 1.0)) if r > 0.0 else math.pi / 2
            t = min(max(polar / angle, (1.0 - r - shell) / depth_grade, 0.0), 1.0)
            return fine + t * (size - fine)

        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
        gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
        gmsh.model.mesh.setSizeCallback(cap_size)
    set_mesh_options(order)
    gmsh.model.mesh.generate(3)

    tags, coords, _ = gmsh.model.mesh.getNodes()
    pos = {int(t): snap(coords[3 * i:3 * i + 3]) for i, t in enumerate(tags)}
    tet_type = 11 if order == 2 else 4
    npe = 10 if order == 2 else 4
    _, etags, enodes = gmsh.model.mesh.getElements(3, vol)
    tets = [list(map(int, enodes[0][i * npe:(i + 1) * npe])) for i in range(len(etags[0]))]
    # Boundary triangles of S on the plane z = 0 and on the sphere.
    nf = 6 if order == 2 else 3
    tri_sets = {"symmetry": [], "curved": []}
    for dim, tag in gmsh.model.getEntities(2):
        cx, cy, cz = gmsh.model.occ.getCenterOfMass(dim, tag)
        if abs(cz) < 1e-9:
            kind = "symmetry"
        elif abs(math.sqrt(cx * cx + cy * cy + cz * cz) - 1.0) < 0.2 and abs(cx - cy) > 1e-6 and abs(cy - cz) > 1e-6:
            kind = "curved"
        else:
            continue  # the internal planes x = y, y = z
        _, ft, fn = gmsh.model.mesh.getElements(2, tag)
        tri_sets[kind] += [list(map(int, fn[0][i * nf:(i + 1) * nf])) for i in range(len(ft[0]))]
    gmsh.model.remove()

    # Six copies: new coordinates x'_k = x_perm[k]; merge coincident nodes.
    nodes = MergedNodes()
    cells = []
    faces = {"symmetry_x": [], "symmetry_y": [], "symmetry_z": [], "curved": []}
    for perm in itertools.permutations(range(3)):
        sign = 1
        for i in range(3):
            for j in range(i + 1, 3):
                if perm[i] > perm[j]:
                    sign = -sign
        mapped = {t: nodes.id(tuple(x[perm[k]] for k in range(3))) for t, x in pos.items()}
        for tet in tets:
            c = [mapped[t] for t in tet]
            if sign < 0:
                c = [c[i] for i in TET_MIRROR[tet_type]]
            cells.append(c)
        for tri in tri_sets["curved"]:
            faces["curved"].append([mapped[t] for t in tri])
        # The face z = 0 of S lies, after the permutation, on the plane of the
        # coordinate k with perm[k] = 2.
        axis = "xyz"[perm.index(2)]
        for tri in tri_sets["symmetry"]:
            faces["symmetry_" + axis].append([mapped[t] for t in tri])

    suffix = "" if order == 2 else "-tet4"
    suffix += "-binary" if binary else ""
    out = f"octant-{name}{suffix}.msh"
    write_discrete(out, nodes.xyz, cells, faces, tet_type, binary)
    print(f"{out}: size {size}, order {order}, {len(cells)} tetrahedra, {len(nodes.xyz)} nodes,"
          f" gmsh {gmsh.__version__}")
    gmsh.finalize()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
