"""experiments/cppn_image.py in-process with tiny settings: the PNGs exist at their documented sizes."""

import json

import matplotlib.image
import numpy as np

import experiment_scripts


def test_cppn_image_writes_the_champion_the_target_and_the_contact_sheet(tmp_path):
    script = experiment_scripts.load("cppn_image")
    summary = script.main(["--pop", "10", "--generations", "3", "--train-resolution", "8", "--resolution", "40",
                           "--snapshots", "2", "--max-nodes", "8", "--max-conns", "8", "--target", "ring",
                           "--out", str(tmp_path)])
    champion = matplotlib.image.imread(tmp_path / "champion.png")
    target = matplotlib.image.imread(tmp_path / "target.png")
    assert champion.shape[:2] == target.shape[:2] == (40, 40)
    # The target and two champions (generations 0 and 2), 200 x 230 pixels a tile.
    assert summary["tiles"] == 3 and sorted(summary["snapshots"]) == [0, 2]
    assert matplotlib.image.imread(tmp_path / "contact_sheet.png").shape[:2] == (230, 600)
    assert (tmp_path / "champion_cppn.png").stat().st_size > 0
    written = json.loads((tmp_path / "result.json").read_text())
    assert written["best_mse"] == summary["best_mse"] <= summary["first_mse"]
    # The PNGs hold the intensities: their gray levels (8 bits) give back the MSE the script measured.
    np.testing.assert_allclose(np.mean((champion[..., 0] - target[..., 0]) ** 2), written["render_mse"], atol=2e-3)


def test_targets_are_intensities_on_the_pixel_grid():
    script = experiment_scripts.load("cppn_image")
    for name in script.TARGETS:
        image = script.target_image(name, 16)
        assert image.shape == (16, 16) and 0.0 <= image.min() and image.max() <= 1.0, name
    x, y = script.grid(4)
    np.testing.assert_allclose(x[0], [-0.75, -0.25, 0.25, 0.75])
    np.testing.assert_allclose(y[:, 0], [0.75, 0.25, -0.25, -0.75])
    inputs = script.cppn_inputs(4)
    np.testing.assert_allclose(inputs[:, 2], np.hypot(inputs[:, 0], inputs[:, 1]), rtol=1e-6)
