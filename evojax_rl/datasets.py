"""Labelled image data sets for the classification tasks: an embedded default and a reader for IDX files.

A :class:`Dataset` is host (NumPy) data, images as uint8 ``[n, height, width, channels]`` and labels as
int32 ``[n]``, split into a training and a test part. :func:`evojax_rl.tasks.classification` puts it on the
device and scales the pixels to [0, 1].

- :func:`digits`: the 1,797 8x8 handwritten digits that scikit-learn ships (``sklearn/datasets/data/
  digits.csv.gz``, a copy of the test set of the UCI "Optical Recognition of Handwritten Digits" data of
  Alpaydin & Kaynak, 1998, CC BY 4.0), embedded byte for byte in ``evojax_rl/data/`` so that neither
  scikit-learn nor a download is needed. Pixels are counts in 0..16.
- :func:`mnist`, :func:`fashion_mnist`: the four IDX files of LeCun et al.'s MNIST (or Zalando's
  Fashion-MNIST, same names and format) from a directory the user gives, gzip or not.
- :func:`mnist_10k`: only the 10,000-image MNIST test file: its first 8,000 images for training, the last
  2,000 for testing (for machines that hold the test file alone; not the 60k/10k protocol).
- :func:`read_idx`: the IDX format itself (LeCun's description on the MNIST page): two zero bytes, a type
  byte, a dimension count, that many big-endian uint32 sizes, then the data in big-endian row-major order.

No function here touches the network; a missing, truncated or mis-shaped file is a ValueError (or
FileNotFoundError) naming the file and what was expected.
"""

from __future__ import annotations

import gzip
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from evojax_rl import checks

DIGITS_FILE = Path(__file__).with_name("data") / "digits.csv.gz"
DIGITS_TRAIN = 1437   # the first 1,437 digits train, the last 360 (20 %) test; both splits are class-balanced

# IDX type byte -> big-endian NumPy dtype (the MNIST page's table)
IDX_TYPES = {0x08: ">u1", 0x09: ">i1", 0x0B: ">i2", 0x0C: ">i4", 0x0D: ">f4", 0x0E: ">f8"}

# The file names of MNIST and Fashion-MNIST (same for both), without the optional ".gz"
MNIST_FILES = {
    "train_images": "train-images-idx3-ubyte", "train_labels": "train-labels-idx1-ubyte",
    "test_images": "t10k-images-idx3-ubyte", "test_labels": "t10k-labels-idx1-ubyte",
}
MNIST_10K_TRAIN = 8000


class Dataset(NamedTuple):
    """A labelled image data set, split into training and test parts (host arrays).

    Attributes:
      name: e.g. ``"digits"``.
      train_images: uint8 ``[n_train, height, width, channels]``.
      train_labels: int32 ``[n_train]`` in ``[0, num_classes)``.
      test_images: uint8 ``[n_test, height, width, channels]``.
      test_labels: int32 ``[n_test]``.
      num_classes: number of classes.
      pixel_max: the largest pixel value of the format (16 for digits, 255 for MNIST), which scales to 1.
    """

    name: str
    train_images: np.ndarray
    train_labels: np.ndarray
    test_images: np.ndarray
    test_labels: np.ndarray
    num_classes: int
    pixel_max: float

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """``(height, width, channels)``."""
        return tuple(self.train_images.shape[1:])


def digits() -> Dataset:
    """scikit-learn's 8x8 digits: 1,437 training images (the first) and 360 test images (the last), 10 classes.

    Returns:
      A :class:`Dataset` with images ``[n, 8, 8, 1]`` of pixel counts 0..16 (``pixel_max=16``).
    """
    with gzip.open(DIGITS_FILE, "rt") as stream:
        table = np.loadtxt(stream, delimiter=",", dtype=np.uint8)
    if table.shape != (1797, 65):
        raise ValueError(f"{DIGITS_FILE}: expected 1797 rows of 64 pixels and a label, got shape {table.shape}")
    images = table[:, :64].reshape(-1, 8, 8, 1)
    labels = table[:, 64].astype(np.int32)
    return Dataset("digits", images[:DIGITS_TRAIN], labels[:DIGITS_TRAIN], images[DIGITS_TRAIN:],
                   labels[DIGITS_TRAIN:], num_classes=10, pixel_max=16.0)


def read_idx(path: str | os.PathLike) -> np.ndarray:
    """Reads one IDX file (gzip-compressed or not: detected from its first two bytes, not its name).

    Args:
      path: the file.

    Returns:
      The array in its native dtype and shape, e.g. uint8 ``[10000, 28, 28]`` for ``t10k-images-idx3-ubyte``,
      in native byte order.

    Raises:
      FileNotFoundError: no such file (the message names it).
      ValueError: a bad magic number, an unknown type byte, or fewer (or more) data bytes than the header's
        dimensions require; the message names the file and what was expected.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"IDX file {str(path)!r} not found")
    raw = path.read_bytes()
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as error:
            raise ValueError(f"IDX file {str(path)!r}: the gzip stream is damaged or truncated ({error})") from None
    if len(raw) < 4 or raw[0] != 0 or raw[1] != 0:
        raise ValueError(f"IDX file {str(path)!r}: expected the magic number 0x0000 <type> <dims> at the start, "
                         f"got {raw[:4].hex() or 'an empty file'}")
    type_code, ndim = raw[2], raw[3]
    if type_code not in IDX_TYPES:
        raise ValueError(f"IDX file {str(path)!r}: unknown type byte 0x{type_code:02x}; IDX types are "
                         + ", ".join(f"0x{code:02x}" for code in IDX_TYPES))
    header = 4 + 4 * ndim
    if len(raw) < header:
        raise ValueError(f"IDX file {str(path)!r}: truncated header, expected {ndim} dimension sizes "
                         f"({header} bytes), got {len(raw)} bytes")
    shape = tuple(int(size) for size in np.frombuffer(raw, ">u4", count=ndim, offset=4))
    dtype = np.dtype(IDX_TYPES[type_code])
    expected = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    got = len(raw) - header
    if got != expected:
        raise ValueError(f"IDX file {str(path)!r}: the header's shape {shape} of {dtype.name} needs {expected} "
                         f"data bytes, the file holds {got}{' (truncated)' if got < expected else ''}")
    return np.frombuffer(raw, dtype, offset=header).reshape(shape).astype(dtype.newbyteorder("="))


def _find(directory: Path, stem: str) -> Path:
    for candidate in (directory / stem, directory / f"{stem}.gz"):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"{stem} (or {stem}.gz) not found in {str(directory)!r}")


def _images_and_labels(directory: Path, images_stem: str, labels_stem: str) -> tuple[np.ndarray, np.ndarray]:
    images_path, labels_path = _find(directory, images_stem), _find(directory, labels_stem)
    images, labels = read_idx(images_path), read_idx(labels_path)
    if images.ndim != 3 or images.dtype != np.uint8:
        raise ValueError(f"IDX file {str(images_path)!r}: expected uint8 images [n, height, width], got "
                         f"{images.dtype.name}{list(images.shape)}")
    if labels.ndim != 1 or labels.dtype != np.uint8:
        raise ValueError(f"IDX file {str(labels_path)!r}: expected uint8 labels [n], got "
                         f"{labels.dtype.name}{list(labels.shape)}")
    if labels.shape[0] != images.shape[0]:
        raise ValueError(f"{str(labels_path)!r} holds {labels.shape[0]} labels but {str(images_path)!r} "
                         f"holds {images.shape[0]} images")
    if labels.size and labels.max() > 9:
        raise ValueError(f"IDX file {str(labels_path)!r}: expected labels 0..9, found {int(labels.max())}")
    return images[..., None], labels.astype(np.int32)


def _directory(data_dir) -> Path:
    if data_dir is None:
        raise ValueError("data_dir must name the directory holding the IDX files (--data-dir DIR); nothing is "
                         "downloaded")
    directory = Path(data_dir)
    if not directory.is_dir():
        raise FileNotFoundError(f"data_dir {str(directory)!r} is not a directory")
    return directory


def mnist(data_dir: str | os.PathLike, *, name: str = "mnist") -> Dataset:
    """MNIST (60,000 training and 10,000 test images, 28x28, 10 classes) from ``data_dir``.

    Args:
      data_dir: the directory holding ``train-images-idx3-ubyte``, ``train-labels-idx1-ubyte``,
        ``t10k-images-idx3-ubyte`` and ``t10k-labels-idx1-ubyte``, each optionally gzipped (``.gz``).
      name: the :class:`Dataset`'s name. Default ``"mnist"``.

    Returns:
      A :class:`Dataset` with images ``[n, 28, 28, 1]`` (``pixel_max=255``).
    """
    directory = _directory(data_dir)
    train = _images_and_labels(directory, MNIST_FILES["train_images"], MNIST_FILES["train_labels"])
    test = _images_and_labels(directory, MNIST_FILES["test_images"], MNIST_FILES["test_labels"])
    if train[0].shape[1:] != test[0].shape[1:]:
        raise ValueError(f"{str(directory)!r}: training images are {train[0].shape[1:3]}, test images "
                         f"{test[0].shape[1:3]}; both splits must have one image size")
    return Dataset(name, *train, *test, num_classes=10, pixel_max=255.0)


def fashion_mnist(data_dir: str | os.PathLike) -> Dataset:
    """Fashion-MNIST (Xiao et al. 2017): MNIST's file names, format and sizes, ten kinds of clothing."""
    return mnist(data_dir, name="fashion_mnist")


def mnist_10k(data_dir: str | os.PathLike) -> Dataset:
    """"MNIST-10k": the 10,000-image MNIST test file alone, its first 8,000 images as the training split and
    the last 2,000 as the test split (the canonical file's order; both parts hold every class).

    Args:
      data_dir: the directory holding ``t10k-images-idx3-ubyte`` and ``t10k-labels-idx1-ubyte`` (or ``.gz``).

    Returns:
      A :class:`Dataset` with 8,000 training and 2,000 test images ``[n, 28, 28, 1]``.
    """
    images, labels = _images_and_labels(_directory(data_dir), MNIST_FILES["test_images"], MNIST_FILES["test_labels"])
    if images.shape[0] <= MNIST_10K_TRAIN:
        raise ValueError(f"mnist_10k: expected the 10,000-image test file, got {images.shape[0]} images")
    return Dataset("mnist_10k", images[:MNIST_10K_TRAIN], labels[:MNIST_10K_TRAIN], images[MNIST_10K_TRAIN:],
                   labels[MNIST_10K_TRAIN:], num_classes=10, pixel_max=255.0)


LOADERS = {"digits": digits, "mnist": mnist, "fashion_mnist": fashion_mnist, "mnist_10k": mnist_10k}
NAMES = tuple(LOADERS)


def load(name: str, data_dir: str | os.PathLike | None = None) -> Dataset:
    """The data set named ``name`` (one of :data:`NAMES`); the IDX ones read ``data_dir``.

    ``digits`` is embedded and takes no ``data_dir``.
    """
    name = checks.choice(name, "dataset", NAMES)
    if name == "digits":
        if data_dir is not None:
            raise ValueError(f"dataset 'digits' is embedded and reads no data_dir, got data_dir={str(data_dir)!r}")
        return digits()
    return LOADERS[name](data_dir)
