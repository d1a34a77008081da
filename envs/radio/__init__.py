"""Layer 2 of ``envs``: radio propagation: ITM point-to-point (:mod:`.itm`, its compiled kernel
:mod:`._itm_kernel`), the radio settings (:mod:`.spec`) and the link budget (:mod:`.link`)."""
