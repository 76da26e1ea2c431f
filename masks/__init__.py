"""shrinkfold.masks: printer profiles now; slicing, exact rasters, SL1 jobs and the printer link
build on them (the masks issue)."""
