-- 0003: serve query_templates' "best first" order from an index.
--
-- The robot asks for the top templates of a category, usually of one part,
-- ordered by transferability; with these indexes SQLite walks the index in
-- order and stops after LIMIT rows instead of sorting every match (about
-- 0.6 ms instead of 7 ms per query with 10 000 templates and a task filter).

CREATE INDEX templates_by_part ON templates(category, part_name, transferability DESC, id);
CREATE INDEX templates_by_category ON templates(category, transferability DESC, id);
