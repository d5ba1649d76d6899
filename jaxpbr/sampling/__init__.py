r"""Low-discrepancy sequences, direction samplers and their pdfs.

Conventions:
    * **Local frame.** Samplers work in a right-handed local shading frame whose
      ``z`` axis is the surface normal ``n``, ``x`` the tangent ``t`` and ``y`` the
      bitangent ``b``, so ``n_dot_x = x[..., 2]``. :func:`orthonormal_basis`,
      :func:`world_to_local` and :func:`local_to_world` convert. ``v`` (view),
      ``l`` (light) and ``h`` (half vector) are unit vectors pointing away from the
      surface, as in :mod:`jaxpbr.brdf`.
    * **Uniform numbers.** Every sampler is a deterministic warp of uniform numbers
      ``u`` in :math:`[0, 1)^2`, passed as the first argument with shape
      ``(*batch, 2)``; randomness enters only through :func:`uniform_2d`,
      :func:`cranley_patterson` or a low-discrepancy sequence. ``u[..., 0]`` drives
      the polar angle and ``u[..., 1]`` the azimuth :math:`\phi = 2\pi u_1` (the
      PBRT convention), except for the concentric disk map, which treats both
      alike.
    * **Measure.** Every pdf is a density with respect to solid angle, in
      :math:`\mathrm{sr}^{-1}`, on the unit sphere of directions.
    * **Dtype.** Outputs follow the floating dtype of the inputs (float32 by default,
      float64 under ``jax.enable_x64``); generators take a ``dtype`` option.
    * **Broadcasting.** Samplers and pdfs broadcast over the leading axes of all
      array arguments; ``vmap`` over a leading axis gives the same result.
    * **Programs.** The samplers, pdfs, inverses and frame changes are each one
      jitted program, compiled once per input shape and dtype, so an eager call
      does not compile each of its operations.

Each sampler's docstring states the density of its output, and a comment above the
code derives it. :func:`sample_material` samples a whole material (lobe selection
by approximate albedo) and returns the mixture pdf that Monte Carlo integrators
divide by.

Where things are (the layers in import order; every public name is re-exported
here):

* ``_sequences``: :func:`hammersley`, :func:`sobol_2d`, :func:`r2_sequence`,
  :func:`cranley_patterson`, :func:`uniform_2d` and their exact integer arithmetic;
* ``_frames``: the local frame (:func:`orthonormal_basis`, :func:`world_to_local`,
  :func:`local_to_world`) and :func:`reflect` with its Jacobian
  :func:`reflect_pdf`;
* ``_warps``: uniform sphere and hemisphere and cosine-weighted hemisphere
  samplers and their pdfs;
* ``_microfacet``: GGX normal-distribution and visible-normal samplers, isotropic
  and anisotropic, and their pdfs;
* ``_material``: :func:`sample_material`, :func:`pdf_material`,
  :func:`specular_probability` and :data:`MIN_LOBE_PROBABILITY`;
* ``_inverse``: the inverse warps, direction -> the uniform numbers that produce it.
"""

from jaxpbr.sampling._sequences import (
    cranley_patterson,
    hammersley,
    r2_sequence,
    sobol_2d,
    uniform_2d,
)

# isort: split
from jaxpbr.sampling._frames import (
    local_to_world,
    orthonormal_basis,
    reflect,
    reflect_pdf,
    world_to_local,
)

# isort: split
from jaxpbr.sampling._warps import (
    pdf_cosine_hemisphere,
    pdf_uniform_hemisphere,
    pdf_uniform_sphere,
    sample_cosine_hemisphere,
    sample_uniform_hemisphere,
    sample_uniform_sphere,
)

# isort: split
from jaxpbr.sampling._microfacet import (
    pdf_ggx_ndf,
    pdf_ggx_ndf_anisotropic,
    pdf_ggx_vndf,
    sample_ggx_ndf,
    sample_ggx_ndf_anisotropic,
    sample_ggx_vndf,
)

# isort: split
from jaxpbr.sampling._material import (
    MIN_LOBE_PROBABILITY,
    pdf_material,
    sample_material,
    specular_probability,
)

# isort: split
from jaxpbr.sampling._inverse import (
    invert_cosine_hemisphere,
    invert_ggx_ndf,
    invert_uniform_hemisphere,
    invert_uniform_sphere,
)

__all__ = [
    "MIN_LOBE_PROBABILITY",
    "cranley_patterson",
    "hammersley",
    "invert_cosine_hemisphere",
    "invert_ggx_ndf",
    "invert_uniform_hemisphere",
    "invert_uniform_sphere",
    "local_to_world",
    "orthonormal_basis",
    "pdf_cosine_hemisphere",
    "pdf_ggx_ndf",
    "pdf_ggx_ndf_anisotropic",
    "pdf_ggx_vndf",
    "pdf_material",
    "pdf_uniform_hemisphere",
    "pdf_uniform_sphere",
    "r2_sequence",
    "reflect",
    "reflect_pdf",
    "sample_cosine_hemisphere",
    "sample_ggx_ndf",
    "sample_ggx_ndf_anisotropic",
    "sample_ggx_vndf",
    "sample_material",
    "sample_uniform_hemisphere",
    "sample_uniform_sphere",
    "sobol_2d",
    "specular_probability",
    "uniform_2d",
    "world_to_local",
]
