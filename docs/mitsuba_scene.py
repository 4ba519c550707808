"""One of our scenes as a Mitsuba 3 scene file lit by our exported lights, to score Mitsuba's render
with ``envstrata score`` (README, "Exports, and scoring a render from another renderer"):

    envstrata sample synthetic:sky:16 -n 8 --method median_cut --out l.xml
    python -m docs.mitsuba_scene --lights l.xml --scene ball --width 24 --spp 512 --out scene.xml --interior interior.exr
    mitsuba -m scalar_rgb -o mitsuba.exr scene.xml
    envstrata score mitsuba.exr --scene ball --envmap synthetic:sky:16 --no-ambient --mask interior.exr

The scene file holds the scene's triangles (``SCENE.ply`` beside it, each face with its own corner
normals), its camera, a diffuse BSDF of reflectance 0.5 (our materials' kd; they add an ambient
term ka·A that Mitsuba's BSDF has not: score with ``--no-ambient``), a box pixel filter, the path
integrator with ``max_depth`` 2 (direct light only) and ``<include filename="LIGHTS"/>``.
``--interior`` writes the scene's mask, eroded by two pixels, as an image for ``score --mask``: at
the silhouette Mitsuba's box filter averages in its background, our renderer shoots one ray per
pixel centre.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def write_ply(path, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> None:
    """A binary little-endian PLY of float32 positions and normals (one per vertex) and triangles."""
    header = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    vert = np.concatenate([vertices, normals], axis=1).astype("<f4")
    face = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"], face["i"] = 3, faces
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(vert.tobytes())
        fh.write(face.tobytes())


def write_scene(folder, scene_name: str, lights_file: str, width: int, height: int, spp: int, view: int = 0) -> Path:
    """``folder/scene.xml`` and ``folder/SCENE.ply`` (see the module docstring); the scene file's path."""
    from renderers.camera import view_camera
    from renderers.scenes import get_scene

    folder = Path(folder)
    scene = get_scene(scene_name)
    corners = scene.vertices[scene.faces].reshape(-1, 3)  # unshared corners: each keeps its own normal
    faces = np.arange(len(corners), dtype=np.int32).reshape(-1, 3)
    write_ply(folder / f"{scene.name}.ply", corners, faces, scene.corner_normals.reshape(-1, 3))
    cam = view_camera(scene, view)
    fmt = lambda v: ", ".join(repr(float(c)) for c in v)  # noqa: E731
    (folder / "scene.xml").write_text(f"""<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="2"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="{cam.fov_deg!r}"/><string name="fov_axis" value="y"/>
        <transform name="to_world"><lookat origin="{fmt(cam.eye)}" target="{fmt(cam.target)}" up="{fmt(cam.up)}"/></transform>
        <sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler>
        <film type="hdrfilm"><integer name="width" value="{width}"/><integer name="height" value="{height}"/>
            <rfilter type="box"/><string name="pixel_format" value="rgb"/></film>
    </sensor>
    <shape type="ply"><string name="filename" value="{scene.name}.ply"/><boolean name="face_normals" value="false"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf></shape>
    <include filename="{lights_file}"/>
</scene>
""")
    return folder / "scene.xml"


def interior_mask(scene_name: str, width: int, height: int, view: int = 0, erode: int = 2) -> np.ndarray:
    """(H, W) bool: the scene's pixels, less ``erode`` pixels at its silhouette."""
    import torch

    import renderers
    from pipeline.core.lights import LightSet

    up = LightSet(torch.tensor([[0.0, 1.0, 0.0]]), torch.ones(1, 3))  # any light: only the mask is kept
    mask = renderers.render(scene_name, up, width, height, view=view)[1].cpu().numpy().copy()
    for _ in range(erode):
        mask[1:-1, 1:-1] = mask[1:-1, 1:-1] & mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:]
        mask[[0, -1], :] = mask[:, [0, -1]] = False
    return mask


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--lights", required=True, help="the lights' .xml (envstrata sample --out l.xml), beside --out")
    ap.add_argument("--scene", default="ball", help="one of our scenes (default ball)")
    ap.add_argument("--width", type=int, default=64, help="image width (default 64)")
    ap.add_argument("--height", type=int, help="image height (default: --width)")
    ap.add_argument("--spp", type=int, default=512, help="Mitsuba's samples per pixel (default 512)")
    ap.add_argument("--view", type=int, default=0, help="0 the scene's camera, K the K-th orbit view")
    ap.add_argument("--out", default="scene.xml", help="the scene file (default scene.xml); the .ply goes beside it")
    ap.add_argument("--interior", metavar="EXR", help="also write the scene's eroded mask for score --mask")
    args = ap.parse_args(argv)
    out = Path(args.out)
    height = args.height or args.width
    written = write_scene(out.parent, args.scene, Path(args.lights).name, args.width, height, args.spp, args.view)
    if written != out:
        written.replace(out)
    print(out)
    if args.interior:
        import torch

        from pipeline.core import hdr_io

        mask = interior_mask(args.scene, args.width, height, args.view)
        hdr_io.save(args.interior, torch.from_numpy(mask).float().expand(3, *mask.shape))
        print(args.interior)
    return 0


if __name__ == "__main__":
    sys.exit(main())
