"""A vocabulary tree of binary words and an inverted-index image database, as in DBoW2
(Gálvez-López and Tardós, IEEE T-RO 2012). OpenCV 5 has no BOW classes for binary descriptors,
so this is ours (DESIGN.md).

- ORB descriptors (256 bits, 32 bytes) are clustered by k-majority (k-means with Hamming distance
  and a bitwise majority vote as the centre) into k branches, recursively, L levels deep. The
  leaves are the words.
- A word's weight is its idf, log(N / n_i) over the N training images, n_i of which contain it.
- An image is a tf-idf vector over the words, L1-normalised; two images score
  s(v, w) = 1 - 0.5 |v - w|_1 in [0, 1] (DBoW2's L1 score).
- The database keeps an inverted index word -> (image, weight), so a query only touches the
  images that share a word with it: for L1-normalised vectors,
  |v - w|_1 = 2 - sum over shared words of (|v_i| + |w_i| - |v_i - w_i|)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError

# popcount of every byte value, for Hamming distances on packed descriptors
_POPCOUNT = np.unpackbits(np.arange(256, dtype=np.uint8)[:, None], axis=1).sum(1).astype(np.uint16)
DEFAULT_VOCABULARY = Path(__file__).resolve().parent / "data" / "orb_k10_l4.npz"


def hamming(a: np.ndarray, b: np.ndarray, block: int = 8192) -> np.ndarray:
    """Hamming distances [len(a), len(b)] between two sets of packed binary descriptors."""
    out = np.empty((len(a), len(b)), np.int32)
    for i in range(0, len(a), block):
        out[i:i + block] = _POPCOUNT[a[i:i + block, None, :] ^ b[None, :, :]].sum(-1)
    return out


def orb_features(image: np.ndarray, n_features: int = 500) -> np.ndarray:
    """ORB descriptors [M, 32] uint8 of a grey or colour image."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    orb = cv2.ORB_create(nfeatures=n_features)  # type: ignore[attr-defined]  # in cv2, not in its stubs
    _, desc = orb.detectAndCompute(grey, None)
    return desc if desc is not None else np.zeros((0, 32), np.uint8)


def _majority(desc: np.ndarray) -> np.ndarray:
    bits = np.unpackbits(desc, axis=1)
    return np.packbits(bits.sum(0) * 2 >= len(desc))


def _k_majority(desc: np.ndarray, k: int, rng: np.random.Generator,
                iterations: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """k centres by k-majority with k-means++ seeding; returns the assignment of each descriptor."""
    n = len(desc)
    centres = [desc[rng.integers(n)]]
    d = hamming(desc, np.stack(centres))[:, 0].astype(np.float64)
    for _ in range(1, k):
        p = d ** 2
        if p.sum() == 0:
            break
        centres.append(desc[rng.choice(n, p=p / p.sum())])
        d = np.minimum(d, hamming(desc, centres[-1][None])[:, 0])
    C = np.stack(centres)
    assign = np.full(n, -1)
    for _ in range(iterations):
        new = np.argmin(hamming(desc, C), axis=1)
        if np.array_equal(new, assign):
            break
        assign = new
        C = np.stack([_majority(desc[assign == c]) if np.any(assign == c) else C[c] for c in range(len(C))])
    return C, assign


@dataclass
class Vocabulary:
    k: int
    levels: int
    centres: np.ndarray  # [nodes, 32] uint8; node 0 is the root (no centre)
    children: np.ndarray  # [nodes, k] int32, -1 where none
    word_of_node: np.ndarray  # [nodes] int32, -1 for inner nodes
    idf: np.ndarray  # [words] float64

    @property
    def num_words(self) -> int:
        return len(self.idf)

    # -- training -------------------------------------------------------------------------------
    @classmethod
    def train(cls, images_descriptors: list[np.ndarray], k: int = 10, levels: int = 4, seed: int = 0,
              max_descriptors: int = 200_000) -> "Vocabulary":
        rng = np.random.default_rng(seed)
        all_desc = np.concatenate([d for d in images_descriptors if len(d)])
        if len(all_desc) > max_descriptors:
            all_desc = all_desc[rng.choice(len(all_desc), max_descriptors, replace=False)]
        centres = [np.zeros(32, np.uint8)]
        children = [[-1] * k]
        word_list = [-1]
        stack = [(0, all_desc, 0)]
        while stack:
            node, desc, depth = stack.pop()
            if depth == levels or len(desc) <= k:
                word_list[node] = -2  # a leaf: numbered below
                continue
            C, assign = _k_majority(desc, k, rng)
            for c in range(len(C)):
                child = len(centres)
                centres.append(C[c])
                children.append([-1] * k)
                word_list.append(-1)
                children[node][c] = child
                stack.append((child, desc[assign == c], depth + 1))
        word_of_node = np.array(word_list, np.int32)
        leaves = np.flatnonzero(word_of_node == -2)
        word_of_node[leaves] = np.arange(len(leaves))
        voc = cls(k, levels, np.stack(centres), np.array(children, np.int32), word_of_node, np.ones(len(leaves)))
        # idf over the training images
        n_img = np.zeros(voc.num_words)
        for d in images_descriptors:
            if len(d):
                n_img[np.unique(voc.words(d))] += 1
        N = max(1, sum(1 for d in images_descriptors if len(d)))
        voc.idf = np.log(N / np.maximum(n_img, 1))
        voc.idf[n_img == 0] = math.log(N)  # never seen in training: as rare as can be
        return voc

    # -- use --------------------------------------------------------------------------------------
    def words(self, desc: np.ndarray) -> np.ndarray:
        """The word of each descriptor: down the tree, the nearest child at every level (all
        descriptors at once: each against the k centres of the node it is at)."""
        node = np.zeros(len(desc), np.int64)
        for _ in range(self.levels + 1):
            inner = np.flatnonzero(self.word_of_node[node] < 0)
            if inner.size == 0:
                break
            ch = self.children[node[inner]]  # [n, k]
            d = _POPCOUNT[desc[inner, None, :] ^ self.centres[np.maximum(ch, 0)]].sum(-1).astype(np.int32)
            d[ch < 0] = 1 << 20
            node[inner] = ch[np.arange(inner.size), np.argmin(d, axis=1)]
        return self.word_of_node[node]

    def bow(self, desc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The image's tf-idf vector, L1-normalised, as (word ids, weights)."""
        if len(desc) == 0:
            return np.zeros(0, np.int64), np.zeros(0)
        w = self.words(desc)
        w = w[w >= 0]
        ids, counts = np.unique(w, return_counts=True)
        v = counts / counts.sum() * self.idf[ids]
        s = v.sum()
        return ids, (v / s if s > 0 else v)

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, k=self.k, levels=self.levels, centres=self.centres, children=self.children,
                            word_of_node=self.word_of_node, idf=self.idf)

    @classmethod
    def load(cls, path: str | Path | None = None) -> "Vocabulary":
        path = Path(path) if path else DEFAULT_VOCABULARY
        try:
            z = np.load(path)
            return cls(int(z["k"]), int(z["levels"]), z["centres"], z["children"], z["word_of_node"], z["idf"])
        except FileNotFoundError:
            raise InputError(path, "does not exist: no vocabulary there") from None
        except (KeyError, ValueError, OSError) as e:
            raise InputError(path, f"is not a slamdesk vocabulary (.npz with centres, children, word_of_node, "
                                   f"idf): {e}") from None


def l1_score(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> float:
    """DBoW2's L1 score of two L1-normalised BoW vectors: 1 - 0.5 |a - b|_1."""
    ia, va = a
    ib, vb = b
    common, xa, xb = np.intersect1d(ia, ib, assume_unique=True, return_indices=True)
    if common.size == 0:
        return 0.0
    x, y = va[xa], vb[xb]
    return float(0.5 * np.sum(np.abs(x) + np.abs(y) - np.abs(x - y)))


class ImageDatabase:
    """Images as BoW vectors with an inverted index, queried by the L1 score. Each word's posting
    (the images that have it, and its weight in each) is an array grown by doubling: a query reads
    slices of it, never a list turned into an array again."""

    def __init__(self, num_words: int):
        self._img = [np.empty(0, np.int64) for _ in range(num_words)]
        self._w = [np.empty(0) for _ in range(num_words)]
        self._count = np.zeros(num_words, np.int64)
        self.vectors: list[tuple[np.ndarray, np.ndarray]] = []

    def __len__(self) -> int:
        return len(self.vectors)

    def add(self, vector: tuple[np.ndarray, np.ndarray]) -> int:
        i = len(self.vectors)
        self.vectors.append(vector)
        for w, v in zip(vector[0].tolist(), vector[1].tolist()):
            n = self._count[w]
            if n == len(self._img[w]):
                grow = max(4, 2 * n)
                self._img[w] = np.resize(self._img[w], grow)
                self._w[w] = np.resize(self._w[w], grow)
            self._img[w][n] = i
            self._w[w][n] = v
            self._count[w] = n + 1
        return i

    def _posting(self, w: int) -> tuple[np.ndarray, np.ndarray]:
        n = self._count[w]
        return self._img[w][:n], self._w[w][:n]

    def query(self, vector: tuple[np.ndarray, np.ndarray], max_image: int | None = None) -> np.ndarray:
        """L1 scores [len(self)] of the query against every image (0 where no word is shared);
        only images with an index below `max_image` if given."""
        ids, vals = vector
        if ids.size == 0 or not self.vectors:
            return np.zeros(len(self.vectors))
        imgs, pws, reps = [], [], []
        for w, v in zip(ids.tolist(), vals.tolist()):
            pi, pw = self._posting(w)
            if pi.size:
                imgs.append(pi)
                pws.append(pw)
                reps.append((v, pi.size))
        if not imgs:
            return np.zeros(len(self.vectors))
        v = np.repeat([r[0] for r in reps], [r[1] for r in reps])
        # |v| + |w| - |v - w| = 2 min(v, w) for positive weights
        scores = 0.5 * np.bincount(np.concatenate(imgs), 2.0 * np.minimum(v, np.concatenate(pws)),
                                   minlength=len(self.vectors))
        if max_image is not None:
            scores[max_image:] = 0.0
        return scores
