"""Background traffic draws: the fast draws are numpy's own."""

from __future__ import annotations

import numpy as np

from raist.sim.traffic import CLASS_CDF, GREYS, VEHICLE_CLASSES, choice_cdf, draw, random_color


def test_draw_is_the_draw_of_numpy_choice() -> None:
    names = [f"e{i:03d}" for i in range(40)]
    for seed in range(40):
        n = 1 + seed
        p = np.random.default_rng(1000 + seed).random(n) ** 3
        p = p / p.sum() if seed % 4 else np.full(n, 1.0 / n)  # and the uniform table
        cdf = choice_cdf(p)
        ref, fast = np.random.default_rng(seed), np.random.default_rng(seed)
        for _ in range(30):
            assert ref.choice(np.asarray(names[:n]), p=p) == names[draw(fast, cdf)]
            assert int(ref.choice(n, p=p)) == draw(fast, cdf)
            assert ref.choice(np.asarray(names[:n])) == names[int(fast.integers(n))]
        assert ref.random() == fast.random()  # both generators are in the same state


def test_class_table_and_colours_are_numpys_draws() -> None:
    w = np.asarray([c.weight for c in VEHICLE_CLASSES])
    ref, fast = np.random.default_rng(7), np.random.default_rng(7)
    for _ in range(200):
        assert int(ref.choice(len(w), p=w / w.sum())) == draw(fast, CLASS_CDF)
        if ref.random() < 0.55:  # random_color's grey branch, drawn with choice
            g = int(ref.choice(list(GREYS)))
            assert random_color(fast) == (g, g, g)
        else:
            hue = ref.integers(0, 3)
            base = ref.integers(40, 120, size=3)
            base[hue] = ref.integers(160, 240)
            assert random_color(fast) == tuple(int(v) for v in base)
    assert ref.random() == fast.random()
