"""Plant traits from a coloured point cloud: height, canopy, and every fruit (size, volume, ripeness, truss).

``tomato-nerf traits`` (:mod:`.command`) reads a cloud or a trained run (:mod:`.sources`), puts it in the plant
frame (up = +z, ground z = 0, metres when the scene has a metric scale: :mod:`.frame`), measures the plant
(:mod:`.plant_shape`) and its fruit (colour segmentation :mod:`.segmentation`, clustering :mod:`.fruit`,
spheroid fit :mod:`.spheroid`, USDA ripeness :mod:`.ripeness`, trusses :mod:`.trusses`) and writes
traits.json / traits.csv / traits.png (:mod:`.outputs`, :mod:`.figure`). Every tuned value is a field of
:class:`~tomato_nerf.traits.options.TraitsOptions` (:mod:`.options`), passed down to the stages.
"""
