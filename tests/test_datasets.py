"""Tests for evojax_rl.datasets: the IDX reader on files written here, MNIST's directory layout and errors, the
embedded digits, and the real MNIST test set where the shared data directory holds it."""

import gzip
import hashlib
import struct
from pathlib import Path

import numpy as np
import pytest

from evojax_rl import datasets

MNIST_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "mnist"
if not MNIST_DIR.is_dir():
    MNIST_DIR = Path("/work/shared/data/mnist")


def idx_bytes(array: np.ndarray, type_code: int) -> bytes:
    """An IDX file written by hand from the format's description (not by the reader under test)."""
    header = bytes([0, 0, type_code, array.ndim]) + b"".join(struct.pack(">I", n) for n in array.shape)
    big_endian = {0x08: ">u1", 0x09: ">i1", 0x0B: ">i2", 0x0C: ">i4", 0x0D: ">f4", 0x0E: ">f8"}[type_code]
    return header + array.astype(big_endian).tobytes()


def test_read_idx_uint8_images_plain_and_gzip(tmp_path):
    images = np.arange(2 * 3 * 4, dtype=np.uint8).reshape(2, 3, 4) * 7
    raw = idx_bytes(images, 0x08)
    assert raw[:4] == b"\x00\x00\x08\x03" and raw[4:8] == b"\x00\x00\x00\x02"
    (tmp_path / "plain").write_bytes(raw)
    (tmp_path / "packed").write_bytes(gzip.compress(raw))   # gzip detected from the bytes, not a ".gz" name
    for name in ("plain", "packed"):
        out = datasets.read_idx(tmp_path / name)
        assert out.dtype == np.uint8 and out.shape == (2, 3, 4)
        np.testing.assert_array_equal(out, images)


@pytest.mark.parametrize("type_code,dtype", [(0x09, np.int8), (0x0B, np.int16), (0x0C, np.int32),
                                             (0x0D, np.float32), (0x0E, np.float64)])
def test_read_idx_big_endian_types(tmp_path, type_code, dtype):
    values = np.array([[-3, 1, 258], [70000 if dtype in (np.int32, np.float32, np.float64) else 5, -1, 0]])
    values = values.astype(dtype)
    (tmp_path / "f").write_bytes(idx_bytes(values, type_code))
    out = datasets.read_idx(tmp_path / "f")
    assert out.dtype == np.dtype(dtype) and out.dtype.isnative
    np.testing.assert_array_equal(out, values)


def test_read_idx_errors_name_the_file_and_what_was_expected(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        datasets.read_idx(tmp_path / "nowhere")
    raw = idx_bytes(np.zeros((10, 28, 28), np.uint8), 0x08)
    (tmp_path / "short").write_bytes(raw[:-5])
    with pytest.raises(ValueError, match=r"short.*\(10, 28, 28\).*7840 data bytes, the file holds 7835 \(truncated\)"):
        datasets.read_idx(tmp_path / "short")
    (tmp_path / "long").write_bytes(raw + b"\x00")
    with pytest.raises(ValueError, match="7840 data bytes, the file holds 7841"):
        datasets.read_idx(tmp_path / "long")
    (tmp_path / "magic").write_bytes(b"\x01\x00\x08\x01" + raw[4:])
    with pytest.raises(ValueError, match="magic.*01000801"):
        datasets.read_idx(tmp_path / "magic")
    (tmp_path / "type").write_bytes(b"\x00\x00\x07\x01\x00\x00\x00\x00")
    with pytest.raises(ValueError, match="unknown type byte 0x07"):
        datasets.read_idx(tmp_path / "type")
    (tmp_path / "gz").write_bytes(gzip.compress(raw)[:-20])
    with pytest.raises(ValueError, match="gz.*gzip stream is damaged or truncated"):
        datasets.read_idx(tmp_path / "gz")


def write_mnist(directory: Path, n_train=5, n_test=3, gz=True, labels_train=None):
    rng = np.random.default_rng(0)
    parts = {
        "train-images-idx3-ubyte": (rng.integers(0, 256, (n_train, 28, 28)).astype(np.uint8), 0x08),
        "train-labels-idx1-ubyte": (np.arange(n_train) % 10 if labels_train is None else labels_train, 0x08),
        "t10k-images-idx3-ubyte": (rng.integers(0, 256, (n_test, 28, 28)).astype(np.uint8), 0x08),
        "t10k-labels-idx1-ubyte": ((np.arange(n_test) + 3) % 10, 0x08),
    }
    for stem, (array, code) in parts.items():
        raw = idx_bytes(np.asarray(array), code)
        (directory / (stem + ".gz" if gz else stem)).write_bytes(gzip.compress(raw) if gz else raw)
    return {stem: np.asarray(array) for stem, (array, _) in parts.items()}


@pytest.mark.parametrize("gz", [True, False])
def test_mnist_reads_the_four_files(tmp_path, gz):
    arrays = write_mnist(tmp_path, gz=gz)
    data = datasets.mnist(tmp_path)
    assert data.name == "mnist" and data.num_classes == 10 and data.pixel_max == 255.0
    assert data.image_shape == (28, 28, 1)
    np.testing.assert_array_equal(data.train_images[..., 0], arrays["train-images-idx3-ubyte"])
    np.testing.assert_array_equal(data.test_labels, arrays["t10k-labels-idx1-ubyte"])
    assert data.train_labels.dtype == np.int32
    assert datasets.fashion_mnist(tmp_path).name == "fashion_mnist"
    assert datasets.load("mnist", data_dir=tmp_path).train_images.shape == (5, 28, 28, 1)


def test_mnist_errors(tmp_path):
    with pytest.raises(ValueError, match="data_dir must name the directory"):
        datasets.load("mnist")
    with pytest.raises(FileNotFoundError, match="not a directory"):
        datasets.mnist(tmp_path / "absent")
    with pytest.raises(FileNotFoundError, match=r"train-images-idx3-ubyte \(or train-images-idx3-ubyte.gz\) not found"):
        datasets.mnist(tmp_path)
    write_mnist(tmp_path, labels_train=np.arange(4))   # 5 images, 4 labels
    with pytest.raises(ValueError, match="holds 4 labels but .*train-images-idx3-ubyte.gz' holds 5 images"):
        datasets.mnist(tmp_path)
    # labels where images belong: mis-shaped
    (tmp_path / "train-images-idx3-ubyte.gz").write_bytes(gzip.compress(idx_bytes(np.zeros(5, np.uint8), 0x08)))
    with pytest.raises(ValueError, match=r"expected uint8 images \[n, height, width\], got uint8\[5\]"):
        datasets.mnist(tmp_path)
    with pytest.raises(ValueError, match="embedded and reads no data_dir"):
        datasets.load("digits", data_dir=tmp_path)
    with pytest.raises(ValueError, match="dataset must be one of.*did you mean 'mnist'"):
        datasets.load("mnsit", data_dir=tmp_path)


def test_digits_is_sklearns_file_split_in_two():
    digest = hashlib.sha256(datasets.DIGITS_FILE.read_bytes()).hexdigest()
    # sha256 of scikit-learn's sklearn/datasets/data/digits.csv.gz (unchanged from 0.x to 1.9)
    assert digest == "09f66e6debdee2cd2b5ae59e0d6abbb73fc2b0e0185d2e1957e9ebb51e23aa22"
    data = datasets.digits()
    assert data.train_images.shape == (1437, 8, 8, 1) and data.test_images.shape == (360, 8, 8, 1)
    assert data.train_images.dtype == np.uint8 and int(data.train_images.max()) == 16
    assert data.pixel_max == 16.0 and data.num_classes == 10
    # the first digit of the file is a 0: a ring of ink around an empty centre
    assert data.train_labels[0] == 0 and data.train_images[0, 3:5, 3:5].sum() == 0
    np.testing.assert_array_equal(np.bincount(data.test_labels), [35, 36, 35, 37, 37, 37, 37, 36, 33, 37])


def test_digits_matches_scikit_learn_when_installed():
    sklearn_datasets = pytest.importorskip("sklearn.datasets", reason="scikit-learn is not installed (optional oracle)")
    reference = sklearn_datasets.load_digits()
    data = datasets.digits()
    images = np.concatenate([data.train_images, data.test_images])[..., 0]
    np.testing.assert_array_equal(images, reference.images.astype(np.uint8))
    np.testing.assert_array_equal(np.concatenate([data.train_labels, data.test_labels]), reference.target)


@pytest.mark.skipif(not (MNIST_DIR / "t10k-images-idx3-ubyte.gz").is_file(),
                    reason=f"the MNIST test set is not at {MNIST_DIR} (shared data directory absent)")
def test_real_mnist_test_set():
    images_file = MNIST_DIR / "t10k-images-idx3-ubyte.gz"
    images = datasets.read_idx(images_file)
    assert images.shape == (10000, 28, 28) and images.dtype == np.uint8
    labels = datasets.read_idx(MNIST_DIR / "t10k-labels-idx1-ubyte.gz")
    # The canonical test set begins 7, 2, 1, 0, 4, 1, 4, 9, 5, 9 and holds 980 zeros ... 1009 nines.
    np.testing.assert_array_equal(labels[:10], [7, 2, 1, 0, 4, 1, 4, 9, 5, 9])
    np.testing.assert_array_equal(np.bincount(labels), [980, 1135, 1032, 1010, 982, 892, 958, 1028, 974, 1009])
    # the canonical file (torchvision's checksum of t10k-images-idx3-ubyte.gz)
    assert hashlib.md5(images_file.read_bytes()).hexdigest() == "9fb629c4189551a2d022fa330f9573f3"
    data = datasets.mnist_10k(MNIST_DIR)
    assert data.train_images.shape == (8000, 28, 28, 1) and data.test_images.shape == (2000, 28, 28, 1)
    np.testing.assert_array_equal(data.test_labels, labels[8000:])
    with pytest.raises(FileNotFoundError, match="train-images-idx3-ubyte"):
        datasets.mnist(MNIST_DIR)   # the 60,000-image files are not there
