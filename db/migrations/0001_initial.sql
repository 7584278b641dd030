-- 0001: pipeline data (categories, meshes, objects, segmentations, parts, hands,
-- grasps, templates, transferability weights, evaluation results).
--
-- Conventions (see db/store.py for the full description):
--   * times are REAL seconds since the Unix epoch (UTC);
--   * JSON columns hold UTF-8 JSON text and are CHECKed with json_valid();
--   * arrays are little-endian BLOBs: per-face ids int32, per-face SDF float64,
--     transforms 16 float64 in row-major order (T_to_from, metres);
--   * rows a tutor edits carry a `version` used for optimistic locking.

CREATE TABLE categories (
    name          TEXT PRIMARY KEY,
    description   TEXT NOT NULL DEFAULT '',
    default_count INTEGER NOT NULL CHECK (default_count >= 0),
    length_min_m  REAL NOT NULL CHECK (length_min_m > 0),
    length_max_m  REAL NOT NULL CHECK (length_max_m >= length_min_m)
);

-- Part vocabulary of a category with its default functional labels.
CREATE TABLE category_parts (
    category         TEXT NOT NULL REFERENCES categories(name) ON DELETE CASCADE,
    name             TEXT NOT NULL,
    position         INTEGER NOT NULL,
    functional_label TEXT NOT NULL
        CHECK (functional_label IN ('action', 'attention', 'handle', 'container', 'none')),
    grasp_prohibited INTEGER NOT NULL DEFAULT 0 CHECK (grasp_prohibited IN (0, 1)),
    tasks            TEXT NOT NULL DEFAULT '[]'
        CHECK (json_valid(tasks) AND json_type(tasks) = 'array'),
    PRIMARY KEY (category, name)
);

-- Binary little-endian PLY, keyed and deduplicated by the sha256 of the bytes.
CREATE TABLE meshes (
    sha256     TEXT PRIMARY KEY CHECK (length(sha256) = 64),
    data       BLOB NOT NULL,
    n_vertices INTEGER NOT NULL CHECK (n_vertices >= 0),
    n_faces    INTEGER NOT NULL CHECK (n_faces >= 0)
);

CREATE TABLE objects (
    id            INTEGER PRIMARY KEY,
    name          TEXT NOT NULL UNIQUE,
    category      TEXT NOT NULL REFERENCES categories(name),
    source        TEXT NOT NULL CHECK (source IN ('generated', 'imported')),
    mesh_sha256   TEXT NOT NULL REFERENCES meshes(sha256),
    n_vertices    INTEGER NOT NULL CHECK (n_vertices >= 0),
    n_faces       INTEGER NOT NULL CHECK (n_faces >= 0),
    extent_x      REAL NOT NULL CHECK (extent_x >= 0),
    extent_y      REAL NOT NULL CHECK (extent_y >= 0),
    extent_z      REAL NOT NULL CHECK (extent_z >= 0),
    params        TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(params)),
    -- ground truth of generated objects: int32 per face, index into gt_part_names, -1 = none
    gt_face_part  BLOB,
    gt_part_names TEXT CHECK (gt_part_names IS NULL OR json_valid(gt_part_names)),
    -- the tutor's choice; same-object rule enforced by the trigger below
    current_segmentation_id INTEGER REFERENCES segmentations(id) ON DELETE SET NULL,
    version       INTEGER NOT NULL DEFAULT 1 CHECK (version >= 1),
    created_at    REAL NOT NULL,
    CHECK ((gt_face_part IS NULL) = (gt_part_names IS NULL))
);
CREATE INDEX objects_category ON objects(category);
CREATE INDEX objects_mesh ON objects(mesh_sha256);

CREATE TABLE segmentations (
    id           INTEGER PRIMARY KEY,
    object_id    INTEGER NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
    mode         TEXT NOT NULL,
    params       TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(params)),
    n_faces      INTEGER NOT NULL CHECK (n_faces >= 0),
    n_segments   INTEGER NOT NULL CHECK (n_segments >= 0),
    face_segment BLOB NOT NULL,  -- int32 per face
    face_sdf     BLOB,           -- float64 per face, metres
    version      INTEGER NOT NULL DEFAULT 1 CHECK (version >= 1),  -- of its parts (labels)
    created_at   REAL NOT NULL,
    updated_at   REAL NOT NULL,  -- last time its parts were saved
    UNIQUE (id, object_id)
);
CREATE INDEX segmentations_object ON segmentations(object_id);

CREATE TRIGGER objects_current_segmentation_same_object
BEFORE UPDATE OF current_segmentation_id ON objects
WHEN NEW.current_segmentation_id IS NOT NULL AND NOT EXISTS (
    SELECT 1 FROM segmentations s
    WHERE s.id = NEW.current_segmentation_id AND s.object_id = NEW.id)
BEGIN
    SELECT RAISE(ABORT, 'current segmentation belongs to another object');
END;

CREATE TABLE parts (
    id               INTEGER PRIMARY KEY,
    segmentation_id  INTEGER NOT NULL,
    object_id        INTEGER NOT NULL,
    name             TEXT NOT NULL,
    segment_ids      TEXT NOT NULL CHECK (json_valid(segment_ids)),
    functional_label TEXT NOT NULL
        CHECK (functional_label IN ('action', 'attention', 'handle', 'container', 'none')),
    grasp_prohibited INTEGER NOT NULL DEFAULT 0 CHECK (grasp_prohibited IN (0, 1)),
    tasks            TEXT NOT NULL DEFAULT '[]'
        CHECK (json_valid(tasks) AND json_type(tasks) = 'array'),
    UNIQUE (segmentation_id, name),
    -- a part belongs to a segmentation of its own object
    FOREIGN KEY (segmentation_id, object_id)
        REFERENCES segmentations(id, object_id) ON DELETE CASCADE
);
CREATE INDEX parts_object ON parts(object_id, name);

CREATE TABLE hands (
    name       TEXT PRIMARY KEY,
    urdf_path  TEXT NOT NULL,
    descriptor TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(descriptor)),
    created_at REAL NOT NULL
);

CREATE TABLE grasps (
    id              INTEGER PRIMARY KEY,
    object_id       INTEGER NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
    segmentation_id INTEGER,
    part_name       TEXT NOT NULL,
    hand            TEXT NOT NULL REFERENCES hands(name),
    T_part_tcp      BLOB NOT NULL CHECK (length(T_part_tcp) = 128),
    T_object_part   BLOB CHECK (T_object_part IS NULL OR length(T_object_part) = 128),
    joints          BLOB NOT NULL,  -- float64 per finger joint (rad or m)
    contacts        BLOB NOT NULL,  -- float64 (k, 6): point xyz, unit normal xyz, part frame
    epsilon         REAL NOT NULL CHECK (epsilon >= 0),
    force_closure   INTEGER NOT NULL CHECK (force_closure IN (0, 1)),
    seed            INTEGER,
    created_at      REAL NOT NULL,
    FOREIGN KEY (segmentation_id, object_id)
        REFERENCES segmentations(id, object_id) ON DELETE CASCADE
);
CREATE INDEX grasps_lookup ON grasps(object_id, part_name, hand);

CREATE TABLE templates (
    id                 INTEGER PRIMARY KEY,
    category           TEXT NOT NULL REFERENCES categories(name),
    part_name          TEXT NOT NULL,
    functional_label   TEXT NOT NULL
        CHECK (functional_label IN ('action', 'attention', 'handle', 'container', 'none')),
    tasks              TEXT NOT NULL DEFAULT '[]'
        CHECK (json_valid(tasks) AND json_type(tasks) = 'array'),
    hand               TEXT NOT NULL REFERENCES hands(name),
    T_part_tcp         BLOB NOT NULL CHECK (length(T_part_tcp) = 128),
    T_part_tcp_initial BLOB NOT NULL CHECK (length(T_part_tcp_initial) = 128),
    transferability    REAL NOT NULL,  -- T of the paper, eq. (3)
    q0                 REAL NOT NULL CHECK (q0 BETWEEN 0 AND 1),  -- collision rate
    q1                 REAL NOT NULL CHECK (q1 >= 0),             -- mean epsilon
    q2                 REAL NOT NULL CHECK (q2 BETWEEN 0 AND 1),  -- force-closure rate
    sc                 REAL NOT NULL CHECK (sc BETWEEN 0 AND 1),  -- transfer success rate
    optimised          INTEGER NOT NULL CHECK (optimised IN (0, 1)),
    seed               INTEGER,
    source_grasp_id    INTEGER REFERENCES grasps(id) ON DELETE SET NULL,
    created_at         REAL NOT NULL,
    FOREIGN KEY (category, part_name) REFERENCES category_parts(category, name)
);
CREATE INDEX templates_query ON templates(category, part_name, hand, transferability DESC);

-- Weights w0..w2 of eq. (3); category NULL = one set for all categories.
CREATE TABLE transfer_weights (
    id          INTEGER PRIMARY KEY,
    category    TEXT REFERENCES categories(name) ON DELETE CASCADE,
    w0          REAL NOT NULL,
    w1          REAL NOT NULL,
    w2          REAL NOT NULL,
    fit_quality REAL NOT NULL,
    n_samples   INTEGER NOT NULL CHECK (n_samples >= 0),
    data        TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(data)),
    created_at  REAL NOT NULL
);
CREATE INDEX transfer_weights_category ON transfer_weights(category, created_at);

CREATE TABLE evaluations (
    id         INTEGER PRIMARY KEY,
    kind       TEXT NOT NULL,
    category   TEXT REFERENCES categories(name) ON DELETE CASCADE,
    hand       TEXT REFERENCES hands(name) ON DELETE CASCADE,
    metrics    TEXT NOT NULL CHECK (json_valid(metrics)),
    params     TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(params)),
    created_at REAL NOT NULL
);
