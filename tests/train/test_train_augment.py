"""Training views and the test transform, for 3- and 6-channel images."""

import numpy as np
import pytest
import torch
from PIL import Image
from torchvision.transforms import v2

from mvitac.model import augment
from mvitac.train.config import DataConfig, grayscale_probability
from mvitac.train.data import TwoViews

pytestmark = pytest.mark.usefixtures("single_thread")

MEAN, STD = np.array(augment.IMAGENET_MEAN), np.array(augment.IMAGENET_STD)


def image(h=40, w=50, channels=3, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, channels), dtype=np.uint8)


def test_resize_keeps_the_paper_ratio():
    assert augment.resize_size(224) == 256
    assert augment.resize_size(64) == 73


@pytest.mark.parametrize("channels", [3, 6])
def test_train_views_have_the_crop_size_and_are_random(channels):
    transform = augment.train_transform(32)
    img = image(channels=channels)
    a, b = transform(img), transform(img)
    assert a.shape == (channels, 32, 32) and a.dtype == torch.float32
    assert not torch.equal(a, b)


@pytest.mark.parametrize("shape", [(40, 50, 3), (40, 50, 6), (30, 20, 3), (90, 120, 3)])
def test_square_resize_has_torchvision_resizes_pixels(shape):
    """The copy-free resize against the two-step torchvision pipeline it replaces, shrinking and
    enlarging, for arrays, PIL images and C×H×W tensors."""
    img = image(*shape[:2], channels=shape[2], seed=3)
    reference = v2.Compose([v2.ToImage(), v2.Resize((37, 37), antialias=True)])
    resize = augment.resize_transform(32)  # 32 px crops → a square 37
    expected = reference(img).as_subclass(torch.Tensor)
    assert resize(img).shape == (shape[2], 37, 37) and resize(img).dtype == torch.uint8
    assert torch.equal(resize(img), expected)
    assert torch.equal(resize(torch.from_numpy(img).permute(2, 0, 1).contiguous()), expected)
    if shape[2] == 3:
        pil = Image.fromarray(img)
        assert torch.equal(resize(pil), reference(pil).as_subclass(torch.Tensor))


def test_test_transform_normalises_constant_images_exactly():
    rgb = np.array([200, 100, 30], dtype=np.uint8)
    img = np.broadcast_to(np.concatenate([rgb, rgb[::-1]]), (40, 50, 6)).copy()
    out = augment.test_transform(32)(img)
    assert out.shape == (6, 32, 32)
    expected = np.concatenate([(rgb / 255 - MEAN) / STD, (rgb[::-1] / 255 - MEAN) / STD])
    np.testing.assert_allclose(out.mean(dim=(1, 2)).numpy(), expected, atol=1e-5)
    np.testing.assert_allclose(out.std(dim=(1, 2)).numpy(), 0, atol=1e-5)


def test_test_transform_is_a_deterministic_center_crop():
    img = np.zeros((64, 64, 3), np.uint8)
    img[:, :32] = (255, 0, 0)  # left half red, right half blue
    img[:, 32:] = (0, 0, 255)
    transform = augment.test_transform(32)
    out = transform(img)
    assert torch.equal(out, transform(img))
    red = (np.array([1.0, 0, 0]) - MEAN) / STD
    blue = (np.array([0, 0, 1.0]) - MEAN) / STD
    np.testing.assert_allclose(out[:, 16, 0].numpy(), red, atol=1e-4)
    np.testing.assert_allclose(out[:, 16, -1].numpy(), blue, atol=1e-4)


def test_grayscale_converts_each_sensor_on_its_own():
    gray = augment.SensorGrayscale(p=1.0)
    x = torch.rand(6, 8, 8)
    out = gray(x)
    weights = torch.tensor([0.2989, 0.587, 0.114]).view(3, 1, 1)
    for sensor in range(2):
        luma = (x[3 * sensor:3 * sensor + 3] * weights).sum(0)
        for c in range(3):
            torch.testing.assert_close(out[3 * sensor + c], luma, atol=2e-3, rtol=0)
    other = x.clone()
    other[:3] = torch.rand(3, 8, 8)  # change the left sensor only
    torch.testing.assert_close(gray(other)[3:], out[3:])
    assert torch.equal(augment.SensorGrayscale(p=0.0)(x), x)


def test_grayscale_is_off_for_six_channel_grasp_data():
    assert grayscale_probability(DataConfig(), 6) == 0.0
    assert grayscale_probability(DataConfig(), 3) == 0.2
    assert grayscale_probability(DataConfig(grayscale_p=0.5), 6) == 0.5


def test_two_views_are_seeded_and_leave_the_global_rng_alone():
    sample = {"__key__": "k", "vision.jpg": image(), "tactile_left.jpg": image(seed=1),
              "tactile_right.jpg": image(seed=2)}
    torch.manual_seed(123)
    expected_next = torch.rand(3)
    torch.manual_seed(123)
    views = TwoViews(32, 0.0, 6, seed=7)(sample)
    assert torch.equal(torch.rand(3), expected_next)  # global RNG untouched
    again = TwoViews(32, 0.0, 6, seed=7)(sample)
    other = TwoViews(32, 0.0, 6, seed=8)(sample)
    assert [v.shape[0] for v in views] == [3, 3, 6, 6]
    assert all(torch.equal(a, b) for a, b in zip(views, again))
    assert not torch.equal(views[0], other[0])
    assert not torch.equal(views[0], views[1])  # two independent views of one image


def test_both_sensors_get_the_same_crop_and_flip():
    rgb = image(seed=3)
    out = augment.train_transform(32, grayscale_p=0.5)(np.concatenate([rgb, rgb], axis=-1))
    for _ in range(5):
        torch.testing.assert_close(out[:3], out[3:])
        out = augment.train_transform(32, grayscale_p=0.5)(np.concatenate([rgb, rgb], axis=-1))


# --- batched views on the device (--augment-on device) ------------------------------------------


def test_crop_boxes_follow_random_resized_crop():
    boxes = augment.sample_crop_boxes(4000, 73, torch.Generator().manual_seed(0))
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    assert boxes.min() >= 0 and boxes[:, 2:].max() <= 73
    area = w * h / 73 ** 2
    # rounding to whole pixels moves the bounds by a pixel at most
    assert area.min() > 0.19 and area.max() <= 1.0
    assert (w / h).min() > 0.7 and (w / h).max() < 1.4
    # the same distribution as torchvision's own sampler (which rejects crops that do not fit)
    torch.manual_seed(0)
    reference = torch.tensor([v2.RandomResizedCrop.get_params(torch.zeros(1, 73, 73),
                                                              [0.2, 1.0], [3 / 4, 4 / 3])[2:]
                              for _ in range(4000)], dtype=torch.float)
    ref_area = reference[:, 0] * reference[:, 1] / 73 ** 2
    assert area.mean() == pytest.approx(ref_area.mean().item(), abs=0.015)
    assert area.std() == pytest.approx(ref_area.std().item(), abs=0.015)
    assert len({tuple(b.tolist()) for b in boxes[:100]}) > 90  # positions and sizes vary


def test_batch_views_constant_image_and_determinism():
    rgb = torch.tensor([200, 100, 30], dtype=torch.uint8)
    images = torch.cat([rgb, rgb.flip(0)]).view(1, 6, 1, 1).expand(5, 6, 37, 37).contiguous()
    views = augment.BatchViews(32, grayscale_p=0.0)
    out = views(images, torch.Generator().manual_seed(1))
    assert out.shape == (5, 6, 32, 32) and out.dtype == torch.float32
    rgb = rgb.double().numpy() / 255
    expected = np.concatenate([(rgb - MEAN) / STD, (rgb[::-1] - MEAN) / STD])
    np.testing.assert_allclose(out.mean(dim=(0, 2, 3)).numpy(), expected, atol=1e-5)
    noise = torch.randint(0, 256, (5, 3, 37, 37), dtype=torch.uint8)
    a = views(noise, torch.Generator().manual_seed(2))
    assert torch.equal(a, views(noise, torch.Generator().manual_seed(2)))
    assert not torch.equal(a, views(noise, torch.Generator().manual_seed(3)))


def test_batch_views_flip_half_the_images_and_gray_each_sensor():
    images = torch.zeros(200, 3, 32, 32, dtype=torch.uint8)
    images[:, 0, :, :16] = 255  # left half red, right half blue
    images[:, 2, :, 16:] = 255
    out = augment.BatchViews(32, grayscale_p=0.0, scale=(1.0, 1.0))(
        images, torch.Generator().manual_seed(4))
    red = (1 - MEAN[0]) / STD[0]
    left_red = torch.isclose(out[:, 0, 16, 0], torch.tensor(red, dtype=out.dtype), atol=1e-4)
    right_red = torch.isclose(out[:, 0, 16, -1], torch.tensor(red, dtype=out.dtype), atol=1e-4)
    assert torch.all(left_red ^ right_red)  # every image is either as is or mirrored
    assert 0.35 < left_red.float().mean() < 0.65
    two = torch.randint(0, 256, (3, 6, 32, 32), dtype=torch.uint8)
    gray = augment.BatchViews(32, grayscale_p=1.0, scale=(1.0, 1.0))(
        two, torch.Generator().manual_seed(5))
    x = two.double() / 255
    for sensor in range(2):
        luma = (x[:, 3 * sensor:3 * sensor + 3] * torch.tensor(augment.LUMA, dtype=torch.double)
                .view(1, 3, 1, 1)).sum(1)
        for c in range(3):
            restored = gray[:, 3 * sensor + c].double() * STD[c] + MEAN[c]
            unflipped = torch.where(torch.isclose(restored, luma, atol=1e-4).all(-1).all(-1)
                                    [:, None, None], restored, restored.flip(-1))
            torch.testing.assert_close(unflipped, luma, atol=1e-4, rtol=0)
