-- 0004: the unit a run's samples arrive in. Samples are converted to degrees
-- on ingest (Store::InsertSamples) and stored in degrees whatever the unit;
-- the unit is kept so that the fits know what was declared (the radian
-- warning is given only to runs declared in degrees) and the API shows it.
ALTER TABLE runs ADD COLUMN angle_unit TEXT NOT NULL DEFAULT 'deg'
  CHECK (angle_unit IN ('deg', 'rad', 'arcsec'));
