"""Image preprocessing used by remote policies, with numpy and PIL only."""
from __future__ import annotations

import numpy as np


def resize_with_pad(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Scale ``image`` (HxWxC uint8, or a batch ...xHxWxC) to fit in ``height x width`` keeping its
    aspect ratio (bilinear, PIL), then center it on black padding: what ``tf.image.resize_with_pad``
    does and what openpi's LIBERO client sends (224x224). Already the right size: returned as is."""
    from PIL import Image

    img = np.asarray(image)
    if img.shape[-3:-1] == (height, width):
        return img
    if img.ndim > 3:
        flat = img.reshape(-1, *img.shape[-3:])
        out = np.stack([resize_with_pad(im, height, width) for im in flat])
        return out.reshape(*img.shape[:-3], *out.shape[-3:])
    src = Image.fromarray(img)
    w0, h0 = src.size
    scale = max(w0 / width, h0 / height)
    new_h, new_w = int(h0 / scale), int(w0 / scale)
    scaled = src.resize((new_w, new_h), resample=Image.BILINEAR)
    canvas = Image.new(scaled.mode, (width, height), 0)
    canvas.paste(scaled, (max(0, int((width - new_w) / 2)), max(0, int((height - new_h) / 2))))
    return np.asarray(canvas)


def jpeg_lanczos_resize(image: np.ndarray, height: int, width: int, quality: int = 95) -> np.ndarray:
    """JPEG round trip (``quality``, 4:2:0), then a Lanczos resize to ``height x width`` (PIL, antialiased
    on downscaling): the steps of OpenVLA-OFT's ``resize_image_for_policy``
    (experiments/robot/openvla_utils.py: tf.image.encode_jpeg + decode_image + resize lanczos3,
    antialias=True, round and clip), done with PIL instead of TensorFlow: the same operations, not
    bit-identical (different JPEG decoder DCT and Lanczos kernel sampling)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buf, format="JPEG", quality=quality)
    buf.seek(0)
    decoded = Image.open(buf).convert("RGB")
    return np.asarray(decoded.resize((width, height), resample=Image.LANCZOS))
