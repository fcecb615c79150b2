# A bone-like phalanx (solid of revolution with condyles at both ends), made
# once with trimesh.creation.revolve; the STL is modelled along z and is scaled
# to each phalanx's length, height and width at build time.
stl: bone.stl
axis: z
