"""Materials: a plugin kind (a frozen description + a registry), and the mathematics of their lobes.

>>> from harness.materials import parse_material
>>> parse_material("roughness:0.5")
Material(name='ggx:0.25', kind='ggx', alpha=0.25)

Registered here (one module each, with its citation):

=================  ==========================================  ====================
text               Mitsuba 3 BSDF                              module
=================  ==========================================  ====================
``diffuse``        ``diffuse`` (the scene's albedo)            :mod:`.diffuse`
``ggx:ALPHA``      ``roughconductor`` ggx, material none       :mod:`.ggx`
``roughness:R``    alias of ``ggx:R**2``                       :mod:`.ggx`
``mirror``         ``conductor``, material none                :mod:`.mirror`
``plastic:ALPHA``  ``roughplastic`` ggx over the albedo        :mod:`.plastic`
=================  ==========================================  ====================

Mathematics: :mod:`.roughness` (roughness -> alpha, the one place),
:mod:`.lobes` (zonal coefficients of GGX and Phong lobes), :mod:`.dfg`
(directional albedo / split-sum table of the white GGX conductor).
"""

from .base import MATERIALS, Material, material_syntaxes, parse_material, register_material
from . import diffuse, ggx, mirror, plastic  # noqa: F401  (register)
from .dfg import SHADOWING, DFGTable, dfg_table, directional_albedo, scale_bias
from .diffuse import DIFFUSE
from .ggx import ggx_material
from .lobes import bakinglab_fit, ggx_zonal_coefficients, phong_zonal_coefficients
from .mirror import MIRROR
from .plastic import plastic_material
from .roughness import alpha_from_roughness, roughness_from_alpha

__all__ = ["DIFFUSE", "MATERIALS", "MIRROR", "SHADOWING", "DFGTable", "Material", "alpha_from_roughness",
           "bakinglab_fit", "dfg_table", "directional_albedo", "ggx_material", "ggx_zonal_coefficients",
           "material_syntaxes", "parse_material", "phong_zonal_coefficients", "plastic_material",
           "register_material", "roughness_from_alpha", "scale_bias"]
