// Ceres Solver on a stereo bundle-adjustment problem in the text format of
// shared/data/ba/README.md, for comparison with `ivslam ba` (host/benches/ba_vs_ceres.sh).
//
// Same model as the Rust solver: residual (1/1.2^octave)·([uL v uR]_proj − obs), Huber(delta)
// per observation, pose 0 constant, points eliminated first (Schur), Levenberg–Marquardt, one
// thread, function/gradient/parameter tolerances 1e-8/1e-12/1e-10. Poses are parameterised as
// angle-axis + translation of T_cw (what the file stores), with automatic differentiation.
//
// usage: ba_ceres PROBLEM.txt [MAX_ITER] [dense_schur|sparse_schur]
// prints `key value` lines: initial_cost, final_cost, iterations, solve_ms, the time split
// (jacobian_ms, residual_ms, linear_solver_ms), termination.

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

namespace {

struct Obs {
  int kf, pt, octave;
  double ul, v, ur, delta;
};

struct StereoResidual {
  StereoResidual(const double* cam, const Obs& o)
      : fx(cam[0]), fy(cam[1]), cx(cam[2]), cy(cam[3]), bf(cam[4]),
        ul(o.ul), v(o.v), ur(o.ur), scale(1.0 / std::pow(1.2, o.octave)) {}

  template <typename T>
  bool operator()(const T* pose, const T* point, T* r) const {
    T p[3];
    ceres::AngleAxisRotatePoint(pose, point, p);
    p[0] += pose[3];
    p[1] += pose[4];
    p[2] += pose[5];
    const T iz = T(1.0) / p[2];
    const T u = T(fx) * p[0] * iz + T(cx);
    const T vv = T(fy) * p[1] * iz + T(cy);
    const T urp = u - T(bf) * iz;
    r[0] = T(scale) * (u - T(ul));
    r[1] = T(scale) * (vv - T(v));
    r[2] = T(scale) * (urp - T(ur));
    return true;
  }

  double fx, fy, cx, cy, bf, ul, v, ur, scale;
};

[[noreturn]] void fail(const std::string& what, int line) {
  std::cerr << "error: line " << line << ": " << what << "\n";
  std::exit(1);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: ba_ceres PROBLEM.txt [MAX_ITER] [dense_schur|sparse_schur]\n";
    return 2;
  }
  const int max_iter = argc > 2 ? std::atoi(argv[2]) : 100;
  const std::string solver = argc > 3 ? argv[3] : "dense_schur";
  std::ifstream in(argv[1]);
  if (!in) {
    std::cerr << "error: cannot read " << argv[1] << "\n";
    return 1;
  }
  double cam[5] = {0, 0, 0, 0, 0};
  std::vector<double> poses, points;
  std::vector<Obs> obs;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream s(line);
    std::string kind, gt;
    s >> kind;
    if (kind == "camera") {
      s >> cam[0] >> cam[1] >> cam[2] >> cam[3] >> cam[4];
    } else if (kind == "counts") {
      int k, n, m;
      s >> k >> n >> m;
      poses.assign(6 * k, 0.0);
      points.assign(3 * n, 0.0);
      obs.reserve(m);
    } else if (kind == "pose") {
      int i;
      s >> i;
      if (i < 0 || 6 * i >= static_cast<int>(poses.size())) fail("pose index", line_no);
      for (int c = 0; c < 6; ++c) s >> poses[6 * i + c];
    } else if (kind == "point") {
      int j;
      s >> j;
      if (j < 0 || 3 * j >= static_cast<int>(points.size())) fail("point index", line_no);
      for (int c = 0; c < 3; ++c) s >> points[3 * j + c];
    } else if (kind == "obs") {
      Obs o;
      int outlier;
      s >> o.kf >> o.pt >> o.octave >> o.ul >> o.v >> o.ur >> o.delta >> outlier;
      if (o.kf < 0 || 6 * o.kf >= static_cast<int>(poses.size()) || o.pt < 0 ||
          3 * o.pt >= static_cast<int>(points.size()))
        fail("observation index", line_no);
      obs.push_back(o);
    } else {
      fail("unknown record " + kind, line_no);
    }
    if (s.fail()) fail("malformed record", line_no);
  }

  ceres::Problem problem;
  for (const Obs& o : obs) {
    auto* cost = new ceres::AutoDiffCostFunction<StereoResidual, 3, 6, 3>(
        new StereoResidual(cam, o));
    problem.AddResidualBlock(cost, new ceres::HuberLoss(o.delta), &poses[6 * o.kf],
                             &points[3 * o.pt]);
  }
  problem.SetParameterBlockConstant(&poses[0]);

  ceres::Solver::Options options;
  options.minimizer_type = ceres::TRUST_REGION;
  options.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  options.linear_solver_type =
      solver == "sparse_schur" ? ceres::SPARSE_SCHUR : ceres::DENSE_SCHUR;
  auto* ordering = new ceres::ParameterBlockOrdering;
  for (size_t j = 0; j < points.size() / 3; ++j) ordering->AddElementToGroup(&points[3 * j], 0);
  for (size_t i = 0; i < poses.size() / 6; ++i) ordering->AddElementToGroup(&poses[6 * i], 1);
  options.linear_solver_ordering.reset(ordering);
  options.num_threads = 1;
  options.max_num_iterations = max_iter;
  options.function_tolerance = 1e-8;
  options.gradient_tolerance = 1e-12;
  options.parameter_tolerance = 1e-10;
  options.logging_type = ceres::SILENT;

  ceres::Solver::Summary summary;
  const auto t0 = std::chrono::steady_clock::now();
  ceres::Solve(options, &problem, &summary);
  const auto t1 = std::chrono::steady_clock::now();
  std::printf("initial_cost %.10e\n", summary.initial_cost);
  std::printf("final_cost %.10e\n", summary.final_cost);
  // summary.iterations holds iteration 0 (the initial evaluation) too.
  std::printf("iterations %d\n", static_cast<int>(summary.iterations.size()) - 1);
  std::printf("solve_ms %.3f\n",
              std::chrono::duration<double, std::milli>(t1 - t0).count());
  std::printf("ceres_total_ms %.3f\n", summary.total_time_in_seconds * 1e3);
  std::printf("jacobian_ms %.3f\n", summary.jacobian_evaluation_time_in_seconds * 1e3);
  std::printf("residual_ms %.3f\n", summary.residual_evaluation_time_in_seconds * 1e3);
  std::printf("linear_solver_ms %.3f\n", summary.linear_solver_time_in_seconds * 1e3);
  std::printf("linear_solver %s\n", solver.c_str());
  std::printf("termination %s\n", ceres::TerminationTypeToString(summary.termination_type));
  return summary.IsSolutionUsable() ? 0 : 1;
}
