"""Screened Poisson surface (pycolmap), trimmed to where points support it and decimated (``poisson``)."""

from __future__ import annotations

from . import MESHERS, Mesher


class Poisson(Mesher):
    """:func:`pipeline.reconstruct.surface.poisson`, then :func:`~pipeline.reconstruct.surface.trim` and
    :func:`~pipeline.reconstruct.surface.simplify` (QEM above ``mesh_max_faces``)."""

    name = "poisson"
    title = "Poisson mesh"
    version = 3  # 2: one thread; 3: the watertight surface kept as a product of its own
    libraries = ("pycolmap", "trimesh")

    def mesh(self, points, normals, work, cfg):
        from .. import surface

        # one thread: multi-threaded PoissonRecon gave a different mesh on every run of the same points
        # (17440 faces each time, 14845-14847 after trimming; measured on the quick example), so the same
        # cache key would stand for different files
        closed = surface.poisson(points, normals, work / "poisson", cfg.poisson_depth, threads=1)
        if closed is not None:
            closed.export(work / "poisson" / "watertight.ply")
        mesh = surface.trim(closed, points) if closed is not None else None
        return surface.simplify(mesh, cfg.mesh_max_faces, work / "poisson") if mesh is not None else None

    def watertight(self, work, cfg):
        """The untrimmed screened-Poisson surface (decimated like the mesh): closed, so it invents the
        side no camera saw; precision would measure that invention, so it is never the scored mesh."""
        import trimesh

        from .. import surface

        path = work / "poisson" / "watertight.ply"
        if not path.exists():
            return None
        closed = trimesh.load(path, process=False, force="mesh")
        return surface.simplify(closed, cfg.mesh_max_faces, work / "poisson" / "watertight")


MESHERS.register(Poisson)
