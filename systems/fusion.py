"""S3 as a Drake LeafSystem: observed surface and contacts in, the GPIS out.

Ports:
    input  observed_surface (abstract vhgrasp.perception.surface.ObservedSurface)
    input  contacts         (abstract: a (K, 3) array or a list of 3-vectors,
                             world frame; optional, unconnected = no contacts)
    output gpis             (abstract vhgrasp.perception.gpis.Gpis)

The GPIS is fitted on demand when the output is evaluated and cached by Drake
until an input changes; fitting errors (`GpisError`) propagate.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from vhgrasp.perception.gpis import Gpis, GpisConfig
from vhgrasp.perception.surface import ObservedSurface


class FusionSystem(LeafSystem):
    """Wraps `vhgrasp.perception.gpis.Gpis.fit`.

    Args:
        config: GPIS parameters.
    """

    def __init__(self, config: GpisConfig = GpisConfig()):
        super().__init__()
        self.set_name("fusion")
        self._config = config
        placeholder = ObservedSurface(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))
        self._surface_port = self.DeclareAbstractInputPort(
            "observed_surface", AbstractValue.Make(placeholder)
        )
        self._contacts_port = self.DeclareAbstractInputPort(
            "contacts", AbstractValue.Make(np.zeros((0, 3)))
        )
        # The model value is allocated empty (None) and filled by the calc.
        self.DeclareAbstractOutputPort(
            "gpis", lambda: AbstractValue.Make(object()), self._calc_gpis
        )

    def _calc_gpis(self, context, output):
        surface = self._surface_port.Eval(context)
        if not isinstance(surface, ObservedSurface):
            raise TypeError(
                f"observed_surface must be a vhgrasp.perception.surface.ObservedSurface, got {type(surface).__name__}"
            )
        contacts = np.zeros((0, 3))
        if self._contacts_port.HasValue(context):
            contacts = np.asarray(self._contacts_port.Eval(context), dtype=float).reshape(-1, 3)
        output.set_value(Gpis.from_observed_surface(surface, contacts, self._config))
