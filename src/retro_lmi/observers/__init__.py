"""Observer designs (zero, conventional, naive, retrofit), local gain synthesis and
state-space realisations of the eq. 2 and eq. 6 observers."""

from __future__ import annotations

from .designs import DESIGNS as DESIGNS
from .designs import Design as Design
from .designs import conventional_design as conventional_design
from .designs import design as design
from .designs import naive_design as naive_design
from .designs import retrofit_design as retrofit_design
from .designs import zero_design as zero_design
from .local import LocalGain as LocalGain
from .local import LocalLMISynthesizer as LocalLMISynthesizer
from .local import Region as Region
from .local import check_detectable as check_detectable
from .local import lmi_gain as lmi_gain
from .local import max_decay_gain as max_decay_gain
from .local import riccati_gain as riccati_gain
from .realize import ObserverRealization as ObserverRealization
from .realize import error_matrix as error_matrix
from .realize import observer as observer
from .realize import retrofit_condition_markov as retrofit_condition_markov
