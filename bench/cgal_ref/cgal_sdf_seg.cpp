// cgal_sdf_seg: CGAL's Surface_mesh_segmentation on one mesh, every stage written out, so the
// project's SDF segmentation (planner/sdf.py, planner/segmentation.py) can be compared with
// CGAL face for face. A test oracle built by build.sh beside it, not part of the product.
//
// Usage: cgal_sdf_seg MESH OUT.json [--k K] [--lambda L] [--rays N] [--cone-angle RAD]
//                     [--precise] [--cluster-ids] [--allow-skip]
//
// MESH is any polygon soup CGAL reads (OFF, OBJ, PLY, STL), triangles only. Its faces are
// inserted one by one into a Surface_mesh in file order, so entry i of every output array is
// face i of the file. A face the mesh cannot take (non-manifold, flipped, degenerate) is an
// error, or with --allow-skip gets null values and segment -1.
//
// OUT.json: "sdf_raw" (CGAL::sdf_values, postprocess=false, mesh units, -1 where no ray gave
// a value), "sdf" (after CGAL::sdf_values_postprocessing: holes filled, bilateral smoothing,
// normalised to [0, 1]), "segment" (CGAL::segmentation_from_sdf_values: segment ids, or
// cluster ids with --cluster-ids), "n_segments", "faces", and "meta" (parameters, CGAL
// version, counts, value ranges, seconds per stage).
// Exit status: 0 done, 2 bad arguments or mesh (one line on stderr), 1 output not written.

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/IO/polygon_soup_io.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/mesh_segmentation.h>
#include <CGAL/version_macros.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

typedef CGAL::Exact_predicates_inexact_constructions_kernel Kernel;
typedef Kernel::Point_3 Point;
typedef CGAL::Surface_mesh<Point> Mesh;
typedef Mesh::Face_index Face;

namespace {

struct Options {
  std::string mesh, out;
  std::size_t k = 5;                      // number_of_clusters
  double lambda = 0.26;                   // smoothing_lambda
  std::size_t rays = 25;                  // number_of_rays
  double cone_angle = 2.0 / 3.0 * CGAL_PI;
  bool precise = false;                   // Fast_sdf_calculation_mode = false
  bool cluster_ids = false;               // output_cluster_ids
  bool allow_skip = false;
};

const char* const kUsage =
    "usage: cgal_sdf_seg MESH OUT.json [--k K] [--lambda L] [--rays N] [--cone-angle RAD]\n"
    "                    [--precise] [--cluster-ids] [--allow-skip]\n"
    "  --k K            Gaussian clusters, number_of_clusters (default 5)\n"
    "  --lambda L       smoothing_lambda, >= 0 (default 0.26)\n"
    "  --rays N         rays per face, number_of_rays (default 25)\n"
    "  --cone-angle A   opening of each face's cone of rays, radians in (0, pi) (default 2pi/3)\n"
    "  --precise        Fast_sdf_calculation_mode=false (default: CGAL's fast mode)\n"
    "  --cluster-ids    segment holds cluster ids (output_cluster_ids=true)\n"
    "  --allow-skip     faces the mesh cannot take get null / -1 instead of an error\n";

[[noreturn]] void bad(const std::string& message) {
  std::fprintf(stderr, "cgal_sdf_seg: %s\n", message.c_str());
  std::exit(2);
}

std::size_t positive_int(const char* name, const char* text) {
  char* end = nullptr;
  long v = std::strtol(text, &end, 10);
  if (end == text || *end != '\0' || v <= 0) bad(std::string(name) + " needs a positive integer, got " + text);
  return static_cast<std::size_t>(v);
}

double number(const char* name, const char* text) {
  char* end = nullptr;
  double v = std::strtod(text, &end);
  if (end == text || *end != '\0' || !std::isfinite(v)) bad(std::string(name) + " needs a number, got " + text);
  return v;
}

Options parse(int argc, char** argv) {
  Options o;
  std::vector<std::string> positional;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> const char* {
      if (i + 1 >= argc) bad(a + " needs a value");
      return argv[++i];
    };
    if (a == "-h" || a == "--help") { std::fputs(kUsage, stdout); std::exit(0); }
    else if (a == "--k" || a == "-k") o.k = positive_int("--k", value());
    else if (a == "--lambda" || a == "-l") o.lambda = number("--lambda", value());
    else if (a == "--rays") o.rays = positive_int("--rays", value());
    else if (a == "--cone-angle") o.cone_angle = number("--cone-angle", value());
    else if (a == "--precise") o.precise = true;
    else if (a == "--cluster-ids") o.cluster_ids = true;
    else if (a == "--allow-skip") o.allow_skip = true;
    else if (a.size() > 1 && a[0] == '-') bad("unknown option " + a + " (--help lists them)");
    else positional.push_back(a);
  }
  if (positional.size() != 2) bad("needs MESH and OUT.json (--help for usage)");
  if (o.lambda < 0) bad("--lambda must be >= 0");
  if (!(o.cone_angle > 0 && o.cone_angle < CGAL_PI)) bad("--cone-angle must be in (0, pi) radians");
  o.mesh = positional[0];
  o.out = positional[1];
  return o;
}

// The mesh and, per input face, the mesh face it became (null where it was skipped).
struct Input {
  Mesh mesh;
  std::vector<Face> face_of;
  std::size_t vertices = 0, skipped = 0;
};

Input read_mesh(const Options& o) {
  std::vector<Point> points;
  std::vector<std::vector<std::size_t> > polygons;
  if (!CGAL::IO::read_polygon_soup(o.mesh, points, polygons) || polygons.empty())
    bad("cannot read a polygon soup from " + o.mesh);
  Input in;
  in.vertices = points.size();
  std::vector<Mesh::Vertex_index> vertex;
  vertex.reserve(points.size());
  for (const Point& p : points) vertex.push_back(in.mesh.add_vertex(p));
  in.face_of.reserve(polygons.size());
  for (std::size_t i = 0; i < polygons.size(); ++i) {
    const std::vector<std::size_t>& p = polygons[i];
    if (p.size() != 3) bad("face " + std::to_string(i) + " is not a triangle; triangulate first");
    for (std::size_t v : p)
      if (v >= points.size()) bad("face " + std::to_string(i) + " names a vertex out of range");
    Face f = Mesh::null_face();
    if (p[0] != p[1] && p[1] != p[2] && p[2] != p[0])
      f = in.mesh.add_face(vertex[p[0]], vertex[p[1]], vertex[p[2]]);
    if (f == Mesh::null_face()) {
      if (!o.allow_skip)
        bad("face " + std::to_string(i) + " cannot join the mesh (non-manifold, flipped or "
            "degenerate); repair the mesh or pass --allow-skip");
      ++in.skipped;
    }
    in.face_of.push_back(f);
  }
  if (in.skipped == polygons.size()) bad("no face of " + o.mesh + " could join the mesh");
  return in;
}

// Values of a face property, one per input face; NaN (written as null) for skipped faces.
template <class Map>
std::vector<double> per_input_face(const Input& in, const Map& map) {
  std::vector<double> v;
  v.reserve(in.face_of.size());
  for (Face f : in.face_of) v.push_back(f == Mesh::null_face() ? std::nan("") : double(map[f]));
  return v;
}

void put(std::FILE* f, double v) {
  if (std::isfinite(v)) std::fprintf(f, "%.17g", v);
  else std::fputs("null", f);
}

void put_array(std::FILE* f, const char* name, const std::vector<double>& v) {
  std::fprintf(f, "\"%s\":[", name);
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (i) std::fputc(',', f);
    put(f, v[i]);
  }
  std::fputs("],\n", f);
}

}  // namespace

int main(int argc, char** argv) {
  typedef std::chrono::steady_clock Clock;
  const Options o = parse(argc, argv);
  const Clock::time_point t0 = Clock::now();
  Input in = read_mesh(o);
  Mesh& mesh = in.mesh;
  const Clock::time_point t_read = Clock::now();

  Mesh::Property_map<Face, double> sdf = mesh.add_property_map<Face, double>("f:sdf", -1.0).first;
  const std::pair<double, double> raw_range =
      o.precise ? CGAL::sdf_values<false>(mesh, sdf, o.cone_angle, o.rays, false)
                : CGAL::sdf_values<true>(mesh, sdf, o.cone_angle, o.rays, false);
  const std::vector<double> sdf_raw = per_input_face(in, sdf);
  std::size_t raw_missing = 0;
  for (double v : sdf_raw) raw_missing += v < 0;
  const Clock::time_point t_sdf = Clock::now();

  const std::pair<double, double> post_range = CGAL::sdf_values_postprocessing(mesh, sdf);
  const std::vector<double> sdf_post = per_input_face(in, sdf);
  const Clock::time_point t_post = Clock::now();

  Mesh::Property_map<Face, std::size_t> segment =
      mesh.add_property_map<Face, std::size_t>("f:segment", 0).first;
  const std::size_t n_segments =
      CGAL::segmentation_from_sdf_values(mesh, sdf, segment, o.k, o.lambda, o.cluster_ids);
  const Clock::time_point t_seg = Clock::now();

  std::vector<double> segment_ids = per_input_face(in, segment);
  for (double& s : segment_ids)
    if (std::isnan(s)) s = -1;

  auto seconds = [](Clock::time_point a, Clock::time_point b) {
    return std::chrono::duration<double>(b - a).count();
  };
  std::FILE* f = std::fopen(o.out.c_str(), "w");
  if (!f) {
    std::fprintf(stderr, "cgal_sdf_seg: cannot write %s\n", o.out.c_str());
    return 1;
  }
  std::fputc('{', f);
  put_array(f, "sdf_raw", sdf_raw);
  put_array(f, "sdf", sdf_post);
  put_array(f, "segment", segment_ids);
  std::fprintf(f, "\"n_segments\":%zu,\n\"faces\":%zu,\n", n_segments, in.face_of.size());
  std::fprintf(f,
               "\"meta\":{\"cgal_version\":\"%s\",\"k\":%zu,\"lambda\":%.17g,\"rays\":%zu,"
               "\"cone_angle\":%.17g,\"fast_sdf_mode\":%s,\"output_cluster_ids\":%s,"
               "\"vertices\":%zu,\"skipped_faces\":%zu,\"raw_missing_faces\":%zu,",
               CGAL_VERSION_STR, o.k, o.lambda, o.rays, o.cone_angle,
               o.precise ? "false" : "true", o.cluster_ids ? "true" : "false", in.vertices,
               in.skipped, raw_missing);
  // sdf_values returns the raw range; sdf_values_postprocessing the range before normalising
  std::fputs("\"raw_min\":", f);
  put(f, raw_range.first);
  std::fputs(",\"raw_max\":", f);
  put(f, raw_range.second);
  std::fputs(",\"post_min_before_norm\":", f);
  put(f, post_range.first);
  std::fputs(",\"post_max_before_norm\":", f);
  put(f, post_range.second);
  std::fprintf(f,
               ",\"time_s\":{\"read\":%.6f,\"sdf\":%.6f,\"postprocess\":%.6f,"
               "\"segmentation\":%.6f,\"total\":%.6f}}}\n",
               seconds(t0, t_read), seconds(t_read, t_sdf), seconds(t_sdf, t_post),
               seconds(t_post, t_seg), seconds(t0, t_seg));
  if (std::fclose(f) != 0) {
    std::fprintf(stderr, "cgal_sdf_seg: cannot write %s\n", o.out.c_str());
    return 1;
  }
  return 0;
}
