"""jaxpbr.raster.texture: sampling, wrap modes, mips, transforms, tangents, normals."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _tolerances import atol, rtol, transform_rtol
from jax.test_util import check_grads

from jaxpbr import color
from jaxpbr.raster import texture as tex

H, W = 8, 16  # every sampling test uses this level-0 size (one compilation each)

# Sampling through one jitted function: a handful of compilations instead of the
# dozens of eager per-operation ones (the suite's time budget is compile-bound).
_texture = jax.jit(
    tex.texture, static_argnames=("filter", "mag_filter", "mip_filter", "wrap")
)


def _linear_image(a: float = 0.3, b: float = -0.7, c: float = 2.0) -> np.ndarray:
    """Texel (i, j) (column, row) holds a i + b j + c, plus a second channel."""
    j, i = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    f = a * i + b * j + c
    return np.stack([f, 2.0 * f], -1).astype(np.float32)


def _uv(n: int, seed: int, lo: float = -1.5, hi: float = 2.5) -> np.ndarray:
    return np.random.default_rng(seed).uniform(lo, hi, (n, 2)).astype(np.float32)


# Reference wrap modes, from the OpenGL 4.6 specification section 8.14.2 on texel
# coordinates (written independently of the implementation: on coordinates, not
# integer indices).
def _ref_wrap(mode: str, i: np.ndarray, size: int) -> np.ndarray:
    if mode == "repeat":
        return np.mod(i, size)
    if mode == "clamp_to_edge":
        return np.clip(i, 0, size - 1)
    # mirror(a) = a for a >= 0, -(1 + a) otherwise; (size - 1) - mirror((i mod
    # 2 size) - size)
    a = np.mod(i, 2 * size) - size
    mirror = np.where(a >= 0, a, -(1 + a))
    return (size - 1) - mirror


def test_bilinear_reproduces_affine_functions_exactly() -> None:
    image = _linear_image()
    # Interior: the four texels around (uW - 1/2, vH - 1/2) are inside the image.
    uv = _uv(200, 0, lo=0.0, hi=1.0)
    uv[:, 0] = 0.5 / W + uv[:, 0] * (1 - 1.0 / W)
    uv[:, 1] = 0.5 / H + uv[:, 1] * (1 - 1.0 / H)
    got = np.asarray(_texture(image, uv, wrap=("clamp_to_edge", "clamp_to_edge")))
    x, y = uv[:, 0] * W - 0.5, uv[:, 1] * H - 0.5
    want = 0.3 * x - 0.7 * y + 2.0
    np.testing.assert_allclose(got[:, 0], want, rtol=0, atol=2e-5)
    np.testing.assert_allclose(got[:, 1], 2 * want, rtol=0, atol=4e-5)


@pytest.mark.parametrize("mode", list(tex.WRAP_MODES))
def test_wrap_modes_match_their_definitions(mode: str) -> None:
    image = _linear_image()
    uv = _uv(300, 1)
    got = np.asarray(_texture(image, uv, filter="nearest", wrap=(mode, mode)))
    i = np.floor(uv[:, 0] * W).astype(int)
    j = np.floor(uv[:, 1] * H).astype(int)
    want = image[_ref_wrap(mode, j, H), _ref_wrap(mode, i, W)]
    np.testing.assert_array_equal(got, want)
    # Bilinear taps wrap the same way: a texel-centre lookup is that texel.
    centres = (np.stack([i, j], -1) + 0.5) / np.array([W, H])
    got = np.asarray(_texture(image, centres.astype(np.float32), wrap=(mode, mode)))
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_mixed_wrap_per_axis() -> None:
    image = _linear_image()
    uv = np.array([[1.25, -0.25]], np.float32)
    got = _texture(image, uv, filter="nearest", wrap=("repeat", "clamp_to_edge"))
    # u = 1.25 repeats to column 4 of 16; v < 0 clamps to row 0.
    np.testing.assert_array_equal(np.asarray(got)[0], image[0, 4])


def test_mip_chain_shapes_and_box_filter_preserve_the_mean() -> None:
    rng = np.random.default_rng(2)
    for shape in ((8, 16), (6, 10), (5, 7)):
        image = rng.uniform(0, 1, (*shape, 3)).astype(np.float32)
        mips = tex.build_mips(image)
        assert mips.shapes[-1] == (1, 1)
        for (h0, w0), (h1, w1) in zip(mips.shapes, mips.shapes[1:], strict=False):
            assert (h1, w1) == (max(1, h0 // 2), max(1, w0 // 2))
        for k in range(mips.num_levels):
            # Box-filter mips keep the mean: float32 2x2 block sums, ~100 ulp (RTOL).
            np.testing.assert_allclose(
                np.asarray(mips.level(k)).mean((0, 1)),
                image.mean((0, 1)),
                rtol=rtol(np.float32),
            )
    # An even level is the plain 2x2 mean.
    mips = tex.build_mips(rng.uniform(0, 1, (H, W, 2)).astype(np.float32))
    lv0 = np.asarray(mips.level(0))
    want = lv0.reshape(H // 2, 2, W // 2, 2, 2).mean((1, 3))
    np.testing.assert_allclose(np.asarray(mips.level(1)), want, rtol=1e-6)
    assert tex.build_mips(lv0, num_levels=2).num_levels == 2


def test_build_mips_decodes_colour_textures_before_filtering() -> None:
    image = np.zeros((2, 2, 4), np.float32)
    image[0, 0] = 1.0
    mips = tex.build_mips(image, semantic="base_color")
    # sRGB 1 and 0 decode to 1 and 0: the mean of linear values is 1/4 (an encoded
    # mean would decode to srgb_decode(0.25) = 0.0508).
    np.testing.assert_allclose(np.asarray(mips.level(1))[0, 0, :3], 0.25, rtol=1e-6)
    half = tex.build_mips(np.full((1, 1, 3), 0.5, np.float32), semantic="emissive")
    np.testing.assert_allclose(
        np.asarray(half.level(0)), np.asarray(color.srgb_decode(0.5)), rtol=1e-6
    )


def _level_chain() -> tex.MipChain:
    """A chain of H x W whose level k is the constant k (for level selection)."""
    shapes = tex.build_mips(np.zeros((H, W, 1), np.float32)).shapes
    texels = np.concatenate(
        [np.full((h * w, 1), k, np.float32) for k, (h, w) in enumerate(shapes)]
    )
    return tex.MipChain(texels=jnp.asarray(texels), shapes=shapes)


def test_trilinear_blends_the_two_levels_around_lambda() -> None:
    chain = _level_chain()
    lam = np.array([-1.0, 0.0, 0.25, 1.5, 2.0, 3.75, 9.0], np.float32)
    # du/dx = 2^lambda / W: rho = 2^lambda texels per pixel.
    du = np.stack([2.0**lam / W, np.zeros_like(lam)], -1).astype(np.float32)
    dv = np.zeros_like(du)
    uv = np.full_like(du, 0.3)
    top = chain.num_levels - 1
    got = np.asarray(_texture(chain, uv, uv_derivatives=(du, dv)))[:, 0]
    np.testing.assert_allclose(got, np.clip(lam, 0, top), atol=1e-5)
    near = _texture(chain, uv, uv_derivatives=(du, dv), mip_filter="nearest")
    np.testing.assert_allclose(
        np.asarray(near)[:, 0], np.clip(np.ceil(lam + 0.5) - 1, 0, top), atol=0
    )
    none = _texture(chain, uv, uv_derivatives=(du, dv), mip_filter="none")
    np.testing.assert_array_equal(np.asarray(none)[:, 0], 0.0)
    # The larger footprint decides; a v derivative counts in rows (H, not W):
    # dv/dy = 2^1.5 / W is rho = 2^1.5 H / W texels.
    small = np.array([[0.01 / W, 0.0]], np.float32)
    got = _texture(chain, uv[:1], uv_derivatives=(small, du[[3]][:, ::-1]))
    np.testing.assert_allclose(np.asarray(got)[0, 0], 1.5 + math.log2(H / W), atol=1e-5)


def test_magnification_filter_applies_only_when_magnified() -> None:
    image = _linear_image()
    uv = np.array([[0.3, 0.4], [0.3, 0.4]], np.float32)
    d = np.array([[0.25 / W, 0.0], [4.0 / W, 0.0]], np.float32)  # lambda -2, 2
    got = np.asarray(
        _texture(
            image, uv, uv_derivatives=(d, 0 * d), filter="linear", mag_filter="nearest"
        )
    )
    nearest = np.asarray(_texture(image, uv[:1], filter="nearest"))
    linear = np.asarray(_texture(image, uv[:1]))
    np.testing.assert_array_equal(got[0], nearest[0])
    np.testing.assert_allclose(got[1], linear[0])  # one level only: level 0


def test_texture_transform_matrix_matches_the_extension() -> None:
    # KHR_texture_transform README: offset, then rotation, then scale, applied as
    # T R S; a 90-degree rotation maps u to -v: (1, 0) -> (0, -1).
    m = np.asarray(tex.texture_transform_matrix(rotation=math.pi / 2))
    np.testing.assert_allclose(m @ [1.0, 0.0, 1.0], [0.0, -1.0, 1.0], atol=1e-6)
    m = np.asarray(
        tex.texture_transform_matrix(offset=(0.1, 0.2), rotation=0.3, scale=(2.0, 3.0))
    )
    c, s = math.cos(0.3), math.sin(0.3)
    t = np.array([[1, 0, 0.1], [0, 1, 0.2], [0, 0, 1]])
    r = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    sc = np.diag([2.0, 3.0, 1.0])
    np.testing.assert_allclose(m, t @ r @ sc, rtol=1e-6)
    image = _linear_image()
    uv = _uv(5, 3, 0.2, 0.4)
    got = _texture(image, uv, transform=m)
    moved = (np.c_[uv, np.ones(5)] @ m.T)[:, :2].astype(np.float32)
    # The transform applied in float64 then rounded, or in float32: ~100 ulp (RTOL).
    np.testing.assert_allclose(got, _texture(image, moved), rtol=rtol(np.float32))


def test_jit_equals_eager_and_vmap_equals_broadcasting() -> None:
    mips = tex.build_mips(_linear_image())
    uv = _uv(12, 4).reshape(3, 4, 2)
    du = np.full_like(uv, 1.3 / W)
    dv = np.full_like(uv, 0.2 / H)

    def f(m: tex.MipChain, uv: jax.Array, du: jax.Array, dv: jax.Array) -> jax.Array:
        return tex.texture(
            m, uv, uv_derivatives=(du, dv), wrap=("mirrored_repeat", "repeat")
        )

    eager = f(mips, uv, du, dv)
    np.testing.assert_allclose(
        jax.jit(f)(mips, uv, du, dv), eager, rtol=transform_rtol(eager)
    )
    mapped = jax.vmap(f, in_axes=(None, 0, 0, 0))(mips, uv, du, dv)
    np.testing.assert_allclose(mapped, eager, rtol=transform_rtol(eager))
    assert eager.shape == (3, 4, 2)


def test_dtype_is_preserved(float_dtype: type) -> None:
    image = jnp.asarray(_linear_image(), float_dtype)
    uv = jnp.asarray(_uv(3, 5), float_dtype)
    assert tex.texture(image, uv).dtype == float_dtype
    assert tex.build_mips(image).texels.dtype == float_dtype


def test_gradients_match_finite_differences() -> None:
    with jax.enable_x64(True):
        image = jnp.asarray(np.random.default_rng(6).uniform(0, 1, (H, W, 2)))
        mips = tex.build_mips(image)
        # Interior uv away from texel centres (the bilinear kinks).
        uv = jnp.asarray([[0.23, 0.31], [0.61, 0.77], [1.37, -0.41]])
        du = jnp.asarray([[1.7 / W, 0.1 / H]] * 3)
        dv = jnp.asarray([[0.0, 1.2 / H]] * 3)

        def of_texels(img: jax.Array) -> jax.Array:
            return tex.texture(tex.build_mips(img), uv, uv_derivatives=(du, dv))

        def of_uv(uv: jax.Array) -> jax.Array:
            return tex.texture(mips, uv, uv_derivatives=(du, dv))

        def of_derivatives(du: jax.Array) -> jax.Array:
            return tex.texture(mips, uv, uv_derivatives=(du, dv))

        check_grads(jax.jit(of_texels), (image,), order=1, modes=("rev",))
        check_grads(jax.jit(of_uv), (uv,), order=1, modes=("fwd", "rev"), eps=1e-5)
        check_grads(jax.jit(of_derivatives), (du,), order=1, modes=("rev",), eps=1e-6)


def test_gradients_are_finite_at_edges() -> None:
    image = jnp.asarray(_linear_image())
    # Exact edges and texel centres, zero derivatives (lambda undefined).
    uv = jnp.asarray([[0.0, 0.0], [1.0, 1.0], [0.5 / W, 0.5 / H], [-1.0, 2.0]])
    zero = jnp.zeros_like(uv)

    def loss(image: jax.Array, uv: jax.Array, du: jax.Array) -> jax.Array:
        chain = tex.build_mips(image)
        return tex.texture(chain, uv, uv_derivatives=(du, du)).sum()

    grads = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))(image, uv, zero)
    for g in grads:
        assert np.isfinite(np.asarray(g)).all()


def test_bad_options_raise_naming_them() -> None:
    image = _linear_image()
    uv = _uv(1, 0)
    with pytest.raises(ValueError, match=r"filter 'cubic'.*linear, nearest"):
        tex.texture(image, uv, filter="cubic")
    with pytest.raises(ValueError, match=r"wrap mode 'wrap'.*clamp_to_edge"):
        tex.texture(image, uv, wrap=("wrap", "repeat"))
    with pytest.raises(ValueError, match="mip_filter"):
        tex.texture(image, uv, mip_filter="bilinear")
    with pytest.raises(ValueError, match="image must be"):
        tex.build_mips(image[:0])
    with pytest.raises(ValueError, match="num_levels"):
        tex.build_mips(image, num_levels=0)


# --------------------------------------------------------------------------------------
# Tangents and normal maps

_generate_tangents = jax.jit(tex.generate_tangents)
_apply_normal_map = jax.jit(tex.apply_normal_map)


def _grid(mirror_u: bool = False, n: int = 4) -> tuple[np.ndarray, ...]:
    """A bumpy n x n grid over [0, 1]^2 in the z = 0 plane with glTF UVs."""
    t = np.linspace(0.0, 1.0, n + 1)
    x, y = np.meshgrid(t, t, indexing="xy")
    z = 0.1 * np.sin(3 * x) * np.cos(2 * y)
    p = np.stack([x, y, z], -1).reshape(-1, 3)
    # u along +x, v down the image = along -y (glTF).
    uv = np.stack([1 - x if mirror_u else x, 1 - y], -1).reshape(-1, 2)
    nz = np.stack(
        [
            -0.3 * np.cos(3 * x) * np.cos(2 * y),
            0.2 * np.sin(3 * x) * np.sin(2 * y),
            np.ones_like(x),
        ],
        -1,
    ).reshape(-1, 3)
    nz /= np.linalg.norm(nz, axis=-1, keepdims=True)
    tris = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            tris += [[a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1]]
    return (
        p.astype(np.float32),
        nz.astype(np.float32),
        uv.astype(np.float32),
        np.array(tris, np.int32),
    )


def test_generated_tangents_are_orthonormal_with_right_handedness() -> None:
    for mirror, want_w in ((False, 1.0), (True, -1.0)):
        p, n, uv, tris = _grid(mirror)
        t = np.asarray(_generate_tangents(p, n, uv, tris))
        # float32 cross products and normalisations of grid vectors: ~100 ulp of 1.
        np.testing.assert_allclose(np.linalg.norm(t[:, :3], axis=-1), 1.0, rtol=1e-5)
        np.testing.assert_allclose(np.sum(t[:, :3] * n, -1), 0.0, atol=1e-5)
        np.testing.assert_array_equal(t[:, 3], want_w)
        # t follows +u: +x, or -x when u is mirrored.
        assert np.all(t[:, 0] * (-1 if mirror else 1) > 0.8)
        # b = w (n x t) points up the image (+y, towards decreasing v).
        b = t[:, 3:] * np.cross(n, t[:, :3])
        assert np.all(b[:, 1] > 0.8)


def test_generated_tangents_degenerate_input_is_finite() -> None:
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0]], np.float32)
    n = np.array([[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 0]], np.float32)
    uv = np.zeros((4, 2), np.float32)  # zero UV area everywhere
    tris = np.array([[0, 1, 2], [3, 3, 3]], np.int32)
    t = np.asarray(_generate_tangents(p, n, uv, tris))
    assert np.isfinite(t).all()
    np.testing.assert_allclose(np.linalg.norm(t[:3, :3], axis=-1), 1.0, rtol=1e-6)

    def loss(p: jax.Array, uv: jax.Array) -> jax.Array:
        return tex.generate_tangents(p, n, uv, tris).sum()

    grads = jax.jit(jax.grad(loss, argnums=(0, 1)))(jnp.asarray(p), jnp.asarray(uv))
    for g in grads:
        assert np.isfinite(np.asarray(g)).all()


def test_apply_normal_map() -> None:
    n = np.array([0.0, 0.0, 1.0], np.float32)
    t = np.array([1.0, 0.0, 0.0, 1.0], np.float32)
    flat = _apply_normal_map(np.array([0.5, 0.5, 1.0], np.float32), n, t)
    # The flat normal (0.5, 0.5, 1) decodes to +z: a few float32 ulp of 1 (ATOL).
    np.testing.assert_allclose(flat, [0.0, 0.0, 1.0], atol=atol(flat))
    # Green up: +Y of the map is b = w (n x t) = +y here, -y when w = -1.
    up = np.array([0.5, 1.0, 0.5], np.float32)
    np.testing.assert_allclose(_apply_normal_map(up, n, t), [0, 1, 0], atol=1e-6)
    t_mirror = t * np.array([1, 1, 1, -1], np.float32)
    np.testing.assert_allclose(
        _apply_normal_map(up, n, t_mirror), [0, -1, 0], atol=1e-6
    )
    # scale multiplies the tangent-plane part only.
    tilted = np.array([0.75, 0.5, 1.0], np.float32)
    got = np.asarray(_apply_normal_map(tilted, n, t, scale=2.0))
    np.testing.assert_allclose(got, np.array([1.0, 0, 1.0]) / math.sqrt(2), rtol=1e-6)
    # A non-orthogonal, unnormalised tangent is orthogonalised first.
    skew = np.array([2.0, 0.0, 2.0, 1.0], np.float32)
    got = np.asarray(_apply_normal_map(np.array([1.0, 0.5, 0.5]), n, skew))
    np.testing.assert_allclose(got, [1.0, 0.0, 0.0], atol=1e-6)
    zero = jnp.zeros(3)
    g = jax.jit(jax.grad(lambda n: tex.apply_normal_map(up, n, t).sum()))(zero)
    assert np.isfinite(np.asarray(g)).all()
