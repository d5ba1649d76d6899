"""jaxpbr: physically based shading research in JAX.

The public API is what this module re-exports; see ``docs/`` for the conventions
(stated once in :mod:`jaxpbr.brdf`).
"""

from jaxpbr import brdf as brdf
from jaxpbr import color as color
from jaxpbr import envmap as envmap
from jaxpbr import exposure as exposure
from jaxpbr import fit as fit
from jaxpbr import gltf as gltf
from jaxpbr import ibl as ibl
from jaxpbr import inverse as inverse
from jaxpbr import io as io
from jaxpbr import ltc as ltc
from jaxpbr import raster as raster
from jaxpbr import render as render
from jaxpbr import sampling as sampling
from jaxpbr import tonemap as tonemap
from jaxpbr.brdf import MetallicRoughnessMaterial as MetallicRoughnessMaterial
from jaxpbr.brdf import SpecularGlossinessMaterial as SpecularGlossinessMaterial
from jaxpbr.brdf import evaluate as evaluate
from jaxpbr.brdf import evaluate_cosine as evaluate_cosine
from jaxpbr.brdf import fresnel_schlick as fresnel_schlick
from jaxpbr.brdf import ndf_ggx as ndf_ggx
from jaxpbr.brdf import perceptual_roughness_to_alpha as perceptual_roughness_to_alpha
from jaxpbr.brdf import shade_punctual as shade_punctual
from jaxpbr.brdf import (
    visibility_smith_ggx_correlated as visibility_smith_ggx_correlated,
)
from jaxpbr.compilation import enable_compilation_cache as enable_compilation_cache

__version__ = "0.2.0"

__all__ = [
    "MetallicRoughnessMaterial",
    "SpecularGlossinessMaterial",
    "brdf",
    "color",
    "enable_compilation_cache",
    "envmap",
    "evaluate",
    "evaluate_cosine",
    "exposure",
    "fit",
    "fresnel_schlick",
    "gltf",
    "ibl",
    "inverse",
    "io",
    "ltc",
    "ndf_ggx",
    "perceptual_roughness_to_alpha",
    "raster",
    "render",
    "sampling",
    "shade_punctual",
    "tonemap",
    "visibility_smith_ggx_correlated",
]
