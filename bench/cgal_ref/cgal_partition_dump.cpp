// cgal_partition_dump: CGAL's segmentation_from_sdf_values, step by step, with every
// intermediate written out, so the project's --cgal-compatible mode can be compared with
// CGAL stage by stage (build.sh beside it builds it, bench/cgal_energy.py runs it).
//
// It repeats the body of CGAL::internal::Surface_mesh_segmentation::partition (CGAL 5.5,
// Surface_mesh_segmentation.h) with CGAL's own classes: sdf_values + postprocessing,
// log normalisation, Expectation_maximization (k-means initialisation, 1 run), the
// probability matrix, CGAL's dihedral edge weights, and alpha_expansion_graphcut with
// both the MaxFlow back-end (CGAL's default) and boost's Boykov-Kolmogorov back-end.
// It also runs CGAL::segmentation_from_sdf_values(output_cluster_ids=true) to check that
// the replication gives CGAL's own labels.
//
// Usage: cgal_partition_dump MESH.off OUT.txt [--k K] [--lambda L]
// OUT.txt holds whitespace-separated blocks, each "name count" then the values:
//   sdf (normalised, per face), logsdf, init (EM center ids),
//   prob (k x F, row-major by center), edges (E x 2 face ids),
//   weights (E), labels_maxflow (F), labels_boost (F), labels_cgal (F),
//   energy_maxflow, energy_boost (value returned by alpha_expansion_graphcut).
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/IO/polygon_soup_io.h>
#include <CGAL/mesh_segmentation.h>
#include <CGAL/Surface_mesh_segmentation/internal/Expectation_maximization.h>
#include <CGAL/boost/graph/alpha_expansion_graphcut.h>
#include <CGAL/boost/graph/Alpha_expansion_MaxFlow_tag.h>
#include <CGAL/Kernel/global_functions.h>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>
#include <vector>

// Surface_mesh_segmentation.h #undefs its constants at its end; these are its values
static const double CGAL_NORMALIZATION_ALPHA = 5.0;
static const double CGAL_CONVEX_FACTOR = 0.08;
static const double CGAL_SMOOTHING_LAMBDA_MULTIPLIER = 100.0;

typedef CGAL::Exact_predicates_inexact_constructions_kernel K;
typedef K::Point_3 Point;
typedef CGAL::Surface_mesh<Point> Mesh;
typedef boost::graph_traits<Mesh>::face_descriptor face_descriptor;
typedef boost::graph_traits<Mesh>::halfedge_descriptor halfedge_descriptor;

template <class T>
static void block(std::FILE* f, const char* name, const std::vector<T>& v) {
  std::fprintf(f, "%s %zu\n", name, v.size());
  for (const T& x : v) std::fprintf(f, "%.17g\n", static_cast<double>(x));
}

int main(int argc, char** argv) {
  if (argc < 3) {
    std::cerr << "usage: cgal_partition_dump MESH.off OUT.txt [--k K] [--lambda L]\n";
    return 1;
  }
  std::size_t k = 5;
  double lambda = 0.26;
  for (int i = 3; i + 1 < argc; i += 2) {
    std::string a = argv[i];
    if (a == "--k") k = std::atol(argv[i + 1]);
    else if (a == "--lambda") lambda = std::atof(argv[i + 1]);
  }
  std::vector<Point> points;
  std::vector<std::vector<std::size_t> > polygons;
  if (!CGAL::IO::read_polygon_soup(argv[1], points, polygons)) return 2;
  Mesh mesh;
  std::vector<Mesh::Vertex_index> vmap;
  for (const Point& p : points) vmap.push_back(mesh.add_vertex(p));
  for (const auto& p : polygons)
    if (mesh.add_face(vmap[p[0]], vmap[p[1]], vmap[p[2]]) == Mesh::null_face()) return 3;
  const std::size_t F = num_faces(mesh);

  auto sdf_map = mesh.add_property_map<face_descriptor, double>("f:sdf", 0.0).first;
  CGAL::sdf_values(mesh, sdf_map, 2.0 / 3.0 * CGAL_PI, 25, true);
  std::vector<double> sdf;
  for (face_descriptor fd : faces(mesh)) sdf.push_back(sdf_map[fd]);

  // --- partition(), as in Surface_mesh_segmentation.h ---
  const double lam = (std::max)(0.0, lambda) * CGAL_SMOOTHING_LAMBDA_MULTIPLIER;
  std::vector<double> logsdf;
  for (double s : sdf)
    logsdf.push_back(std::log(s * CGAL_NORMALIZATION_ALPHA + 1) /
                     std::log(CGAL_NORMALIZATION_ALPHA + 1));
  CGAL::internal::Expectation_maximization fitter(
      k, logsdf, CGAL::internal::Expectation_maximization::K_MEANS_INITIALIZATION, 1);
  std::vector<std::size_t> init;
  fitter.fill_with_center_ids(init);
  std::vector<std::vector<double> > prob;
  fitter.fill_with_probabilities(prob);
  for (auto& row : prob)
    for (double& p : row) {
      p = -std::log((std::max)(p, 5e-6));
      p = (std::max)(p, std::numeric_limits<double>::epsilon());
    }
  std::vector<std::pair<std::size_t, std::size_t> > edges;
  std::vector<double> weights;
  for (auto e : CGAL::edges(mesh)) {
    halfedge_descriptor hd = halfedge(e, mesh), ohd = opposite(hd, mesh);
    if (is_border(hd, mesh) || is_border(ohd, mesh)) continue;
    edges.emplace_back(face(hd, mesh).idx(), face(ohd, mesh).idx());
    const Point& a = mesh.point(target(hd, mesh));
    const Point& b = mesh.point(target(prev(hd, mesh), mesh));
    const Point& c = mesh.point(target(next(hd, mesh), mesh));
    const Point& d = mesh.point(target(next(ohd, mesh), mesh));
    double n_angle = CGAL::to_double(CGAL::approximate_dihedral_angle(a, b, c, d)) / 180.0;
    bool concave = n_angle > 0;
    double angle = 1 + ((concave ? -1 : +1) * n_angle);
    if (!concave) angle *= CGAL_CONVEX_FACTOR;
    angle = (std::max)(angle, 5e-6);
    weights.push_back(-std::log(angle) * lam);
  }
  std::vector<std::size_t> lab_mf = init, lab_bk = init;
  double e_mf = CGAL::alpha_expansion_graphcut(edges, weights, prob, lab_mf,
                                               CGAL::Alpha_expansion_MaxFlow_tag());
  double e_bk = CGAL::alpha_expansion_graphcut(
      edges, weights, prob, lab_bk, CGAL::Alpha_expansion_boost_adjacency_list_tag());

  auto seg_map = mesh.add_property_map<face_descriptor, std::size_t>("f:sid", 0).first;
  CGAL::segmentation_from_sdf_values(mesh, sdf_map, seg_map, k, lambda, true);
  std::vector<std::size_t> lab_cgal;
  for (face_descriptor fd : faces(mesh)) lab_cgal.push_back(seg_map[fd]);

  std::FILE* f = std::fopen(argv[2], "w");
  if (!f) return 5;
  block(f, "sdf", sdf);
  block(f, "logsdf", logsdf);
  std::vector<double> flat;
  for (auto& row : prob) flat.insert(flat.end(), row.begin(), row.end());
  block(f, "init", init);
  block(f, "prob", flat);
  std::vector<double> ef;
  for (auto& e : edges) { ef.push_back(e.first); ef.push_back(e.second); }
  block(f, "edges", ef);
  block(f, "weights", weights);
  block(f, "labels_maxflow", lab_mf);
  block(f, "labels_boost", lab_bk);
  block(f, "labels_cgal", lab_cgal);
  block(f, "energy_maxflow", std::vector<double>{e_mf});
  block(f, "energy_boost", std::vector<double>{e_bk});
  std::fclose(f);
  std::cerr << "faces=" << F << " edges=" << edges.size() << " E_maxflow=" << e_mf
            << " E_boost=" << e_bk << "\n";
  return 0;
}
