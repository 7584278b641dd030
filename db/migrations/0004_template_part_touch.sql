-- 0004: the part touch of a template, one of its stored measures.
--
-- The mean share of the closed hand's contacts that lie on the target
-- instances' part over a template's transfers (planner.transfer). Templates
-- built before it was measured keep NULL: nothing is known of them, and a
-- made-up 1.0 would pass them off as checked.

ALTER TABLE templates ADD COLUMN part_touch REAL
    CHECK (part_touch IS NULL OR part_touch BETWEEN 0 AND 1);
