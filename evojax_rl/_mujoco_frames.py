"""The child process of :func:`evojax_rl.render.mujoco_frames`: MuJoCo's renderer, offline, on one GL backend.

MuJoCo picks its OpenGL backend (``MUJOCO_GL``: egl, osmesa, glfw) once, when ``mujoco`` is imported, and a
process that replays a brax task imported it long before (brax imports it). So each backend is tried in a
fresh process that sets ``MUJOCO_GL`` first. It runs as a script (``python -P this_file WORK_DIR CAMERA WIDTH
HEIGHT``), not as a module of the package, so that it imports mujoco and numpy only, not JAX.

WORK_DIR holds ``model.mjb`` (the MjModel, :func:`mujoco.mj_saveModel`) and ``qpos.npy`` ([T, nq] float64);
the child writes ``frames.npy`` ([T, HEIGHT, WIDTH, 3] uint8). CAMERA is a camera name or ``-1`` (MuJoCo's
free camera). On failure it prints one line, ``<exception type>: <message>``, to stderr and exits with 1.
"""

import os
import sys


def render(work: str, camera: str, width: int, height: int) -> None:
    import mujoco
    import numpy as np

    model = mujoco.MjModel.from_binary_path(os.path.join(work, "model.mjb"))
    qpos = np.load(os.path.join(work, "qpos.npy"))
    renderer = mujoco.Renderer(model, height=height, width=width)
    try:
        data = mujoco.MjData(model)
        frames = np.lib.format.open_memmap(os.path.join(work, "frames.npy"), mode="w+", dtype=np.uint8,
                                           shape=(len(qpos), height, width, 3))
        for index, q in enumerate(qpos):
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=int(camera) if camera.lstrip("-").isdigit() else camera)
            frames[index] = renderer.render()
        frames.flush()
    finally:
        renderer.close()


if __name__ == "__main__":
    try:
        render(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
    except Exception as error:  # noqa: BLE001 - the parent reports the backend's failure in one line
        message = " ".join(str(error).split())
        print(f"{type(error).__name__}: {message}", file=sys.stderr)
        sys.exit(1)
