"""Photometric effects: deterministic by seed, each effect pushing the image the expected way."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from ropose.composite.photometric import PhotometricConfig, apply_photometric

H, W = 120, 160
OFF = {k: None for k in ("brightness", "contrast", "saturation", "hue_shift_deg", "blur_sigma", "noise_std")}
OFF["jpeg_quality"] = None


def textured(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    image = cv2.resize(rng.integers(40, 216, (12, 16, 3), dtype=np.uint8), (W, H), interpolation=cv2.INTER_NEAREST)
    cv2.line(image, (0, 0), (W, H), (250, 250, 250), 1)
    return image


def only(**effect: object) -> PhotometricConfig:
    return PhotometricConfig.model_validate({**OFF, **effect, "p": 1.0})


def high_frequency_energy(image: np.ndarray) -> float:
    return float(np.abs(cv2.Laplacian(image.astype(np.float32), cv2.CV_32F)).mean())


def test_deterministic_by_seed() -> None:
    image = textured()
    cfg = PhotometricConfig(p=1.0)
    a, rec_a = apply_photometric(image, np.random.default_rng(7), cfg)
    b, rec_b = apply_photometric(image, np.random.default_rng(7), cfg)
    c, _ = apply_photometric(image, np.random.default_rng(8), cfg)
    assert np.array_equal(a, b) and rec_a == rec_b
    assert set(rec_a) == set(OFF)
    assert not np.array_equal(a, c)
    assert a.shape == image.shape and a.dtype == np.uint8


def test_input_is_not_modified() -> None:
    image = textured()
    before = image.copy()
    apply_photometric(image, np.random.default_rng(0), PhotometricConfig(p=1.0))
    assert np.array_equal(image, before)


def test_all_disabled_or_p0_returns_the_input() -> None:
    image = textured()
    for cfg in (PhotometricConfig.model_validate(OFF), PhotometricConfig(p=0.0)):
        out, record = apply_photometric(image, np.random.default_rng(0), cfg)
        assert record == {}
        assert np.array_equal(out, image) and out is not image


def test_brightness_up_raises_the_mean() -> None:
    image = textured()
    out, record = apply_photometric(image, np.random.default_rng(0), only(brightness=(0.1, 0.1)))
    assert record == {"brightness": 0.1}
    assert out.mean() == pytest.approx(image.mean() + 25.5, abs=1.0)


def test_contrast_widens_the_spread_about_the_mean() -> None:
    image = textured()
    out, _ = apply_photometric(image, np.random.default_rng(0), only(contrast=(1.2, 1.2)))
    assert out.std() > image.std() * 1.1
    assert out.mean() == pytest.approx(image.mean(), abs=3.0)


def test_saturation_zero_gives_grey_and_hue_rotates() -> None:
    image = textured()
    grey, _ = apply_photometric(image, np.random.default_rng(0), only(saturation=(0.0, 0.0)))
    assert np.abs(grey.astype(int) - grey[..., :1]).max() <= 1
    red = np.full((4, 4, 3), (200, 40, 40), np.uint8)
    turned, _ = apply_photometric(red, np.random.default_rng(0), only(hue_shift_deg=(30.0, 30.0)))
    hue = lambda img: float(cv2.cvtColor(img, cv2.COLOR_RGB2HSV)[..., 0].mean()) * 2  # noqa: E731
    assert hue(turned) - hue(red) == pytest.approx(30.0, abs=8.0)


def test_blur_reduces_high_frequencies() -> None:
    image = textured()
    out, record = apply_photometric(image, np.random.default_rng(0), only(blur_sigma=(1.0, 1.2)))
    assert 1.0 <= record["blur_sigma"] <= 1.2
    assert high_frequency_energy(out) < 0.8 * high_frequency_energy(image)


def test_noise_raises_the_std_of_a_flat_image() -> None:
    flat = np.full((H, W, 3), 128, np.uint8)
    out, _ = apply_photometric(flat, np.random.default_rng(0), only(noise_std=(5.0, 5.0)))
    assert out.astype(np.float32).std() == pytest.approx(5.0, rel=0.1)
    assert abs(float(out.mean()) - 128) < 0.5


def test_jpeg_keeps_the_shape() -> None:
    image = textured()
    out, record = apply_photometric(image, np.random.default_rng(0), only(jpeg_quality=(30, 30)))
    assert record == {"jpeg_quality": 30}
    assert out.shape == image.shape and out.dtype == np.uint8
    assert not np.array_equal(out, image)


def test_effects_fire_with_probability_p() -> None:
    image = textured()
    cfg = PhotometricConfig(p=0.5)
    counts = [len(apply_photometric(image, np.random.default_rng(s), cfg)[1]) for s in range(200)]
    assert np.mean(counts) == pytest.approx(3.5, abs=0.4)


@pytest.mark.parametrize(
    "bad",
    [{"brightness": (0.2, -0.2)}, {"blur_sigma": (-1.0, 1.0)}, {"jpeg_quality": (0, 90)}, {"p": 1.5}, {"x": 1}],
)
def test_config_validation(bad: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        PhotometricConfig.model_validate(bad)
