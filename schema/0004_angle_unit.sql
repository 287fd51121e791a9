-- 0004: the unit a table's and a run's samples arrive in. Samples are
-- converted to degrees on ingest (Store::InsertSamples) and stored in degrees
-- whatever the unit; the unit is kept so that the fits know what was declared
-- (the radian warning is given only to runs in degrees) and the API shows it.
-- A run takes its table's unit unless it names its own.
ALTER TABLE servo_tables ADD COLUMN angle_unit TEXT NOT NULL DEFAULT 'deg'
  CHECK (angle_unit IN ('deg', 'rad', 'arcsec'));
ALTER TABLE runs ADD COLUMN angle_unit TEXT NOT NULL DEFAULT 'deg'
  CHECK (angle_unit IN ('deg', 'rad', 'arcsec'));
