"""The UMVIC law: ``law`` (eq. 5, the energy store), ``reference`` (link-to-motor references),
``switching`` (the switching conversion), ``pss`` (the power-shaping distributions)."""
