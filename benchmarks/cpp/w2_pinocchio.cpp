// W2 and W3 of benchmarks/README.md through Pinocchio's C++ algorithms in a compiled RK4
// loop: what a C++ user of Pinocchio writes for computed-torque tracking.
//
//   law    tau = M(q) a + b(q, v),  a = q̈_d + Kd (q̇_d - q̇) + Kp (q_d - q),
//          q_d = q0 + 0.5 sin t per joint                    (rnea, or crba + nonLinearEffects)
//   plant  q̈ = M(q)^-1 (tau - b(q, v))                       (aba, or crba + nonLinearEffects
//                                                              + Pinocchio's sparse Cholesky)
//
// The law and the plant each own a pinocchio::Data and evaluate their terms themselves (no
// term of the law is reused by the plant). Fixed-step classical RK4 from rest at q0. The
// whole run is timed (std::chrono::steady_clock, and the process CPU time), best of
// --repeats; one JSON object per line on stdout.
//
//   w2_pinocchio w2 --urdf F --gravity gx,gy,gz --q0 a,b,... [--T 10] [--dt 1e-3]
//                [--kp 100] [--kd 20] [--repeats 5] [--variants rnea_aba,crba_chol]
//                [--mtest q1,q2,...]
//   w2_pinocchio w3 --urdf F --gravity ... --q0 ... [--T 2] [--batch 1000]
//                [--kp-lo 50] [--kp-hi 200] [--threads 1,2] [--repeats 3]
//
// W3: B closed loops with Kp = linspace(kp_lo, kp_hi, B), member after member; with T
// threads the members are split in T contiguous ranges (OpenMP static schedule), one
// law/plant pair of Data per thread.
#include <time.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <omp.h>

#include "pinocchio/algorithm/aba.hpp"
#include "pinocchio/algorithm/cholesky.hpp"
#include "pinocchio/algorithm/crba.hpp"
#include "pinocchio/algorithm/rnea.hpp"
#include "pinocchio/multibody.hpp"


using Eigen::VectorXd;
using pinocchio::Data;
using pinocchio::Model;

namespace {

std::vector<double> parse_list(const std::string & s) {
  std::vector<double> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(std::stod(item));
  return out;
}

struct PlainJoint {
  std::string name;
  int parent;
  char kind;
  double axis[3], R[9], p[3], mass, lever[3], I[9];
};

// The joints of ``urdf`` as Pinocchio's URDF parser reads them: the output of the program
// urdf_plain beside this one (see urdf_plain.cpp for why it is another process).
std::vector<PlainJoint> load_urdf_plain(const std::string & exe_dir, const std::string & urdf) {
  const std::string cmd = "'" + exe_dir + "/urdf_plain' '" + urdf + "'";
  FILE * f = popen(cmd.c_str(), "r");
  if (!f) throw std::runtime_error("cannot run " + cmd);
  std::string text;
  char buf[4096];
  size_t k;
  while ((k = fread(buf, 1, sizeof buf, f)) > 0) text.append(buf, k);
  if (pclose(f) != 0) throw std::runtime_error(cmd + " failed");
  std::vector<PlainJoint> out;
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    std::istringstream in(line);
    PlainJoint j;
    in >> j.name >> j.parent >> j.kind;
    for (double & x : j.axis) in >> x;
    for (double & x : j.R) in >> x;
    for (double & x : j.p) in >> x;
    in >> j.mass;
    for (double & x : j.lever) in >> x;
    for (double & x : j.I) in >> x;
    if (!in) throw std::runtime_error("urdf_plain: cannot read the line '" + line + "'");
    out.push_back(j);
  }
  return out;
}

Model build_model(const std::string & exe_dir, const std::string & urdf,
                  const std::vector<double> & gravity) {
  Model model;
  for (const PlainJoint & j : load_urdf_plain(exe_dir, urdf)) {
    Eigen::Matrix3d R;
    Eigen::Vector3d p, axis, lever;
    Eigen::Matrix3d I;
    for (int r = 0; r < 3; ++r) {
      p[r] = j.p[r];
      axis[r] = j.axis[r];
      lever[r] = j.lever[r];
      for (int c = 0; c < 3; ++c) {
        R(r, c) = j.R[3 * r + c];
        I(r, c) = j.I[3 * r + c];
      }
    }
    const pinocchio::SE3 placement(R, p);
    pinocchio::JointIndex id;
    // the specialised joint types Pinocchio's URDF parser itself picks for a principal axis
    auto principal = [&](int k) { return std::abs(axis[k] - 1.0) < 1e-12; };
    if (j.kind == 'R') {
      if (principal(0)) id = model.addJoint(j.parent, pinocchio::JointModelRX(), placement, j.name);
      else if (principal(1)) id = model.addJoint(j.parent, pinocchio::JointModelRY(), placement, j.name);
      else if (principal(2)) id = model.addJoint(j.parent, pinocchio::JointModelRZ(), placement, j.name);
      else id = model.addJoint(j.parent, pinocchio::JointModelRevoluteUnaligned(axis), placement, j.name);
    } else {
      if (principal(0)) id = model.addJoint(j.parent, pinocchio::JointModelPX(), placement, j.name);
      else if (principal(1)) id = model.addJoint(j.parent, pinocchio::JointModelPY(), placement, j.name);
      else if (principal(2)) id = model.addJoint(j.parent, pinocchio::JointModelPZ(), placement, j.name);
      else id = model.addJoint(j.parent, pinocchio::JointModelPrismaticUnaligned(axis), placement, j.name);
    }
    model.appendBodyToJoint(id, pinocchio::Inertia(j.mass, lever, I), pinocchio::SE3::Identity());
  }
  model.gravity.linear(Eigen::Vector3d(gravity[0], gravity[1], gravity[2]));
  return model;
}

double cpu_now() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

double wall_now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

enum class Variant { RneaAba, CrbaChol };

// One closed loop: the law's and the plant's Data, the RK4 work vectors, no allocation in
// the loop.
struct Loop {
  const Model & model;
  Variant variant;
  Data dl, dp;
  VectorXd q0, a, tau, rhs, q, v, k1, k2, k3, k4, w1, w2, w3, w4, qs, vs;
  double kp, kd;

  Loop(const Model & m, Variant var, const VectorXd & q0_, double kp_, double kd_)
      : model(m), variant(var), dl(m), dp(m), q0(q0_), kp(kp_), kd(kd_) {
    const int n = m.nv;
    for (VectorXd * x : {&a, &tau, &rhs, &q, &v, &k1, &k2, &k3, &k4, &w1, &w2, &w3, &w4, &qs, &vs})
      x->setZero(n);
  }

  // q̈ of the closed loop at (t, q, v) into out
  void acc(double t, const VectorXd & qq, const VectorXd & vv, VectorXd & out) {
    const double s = std::sin(t), c = std::cos(t);
    a.array() = -0.5 * s + kp * (q0.array() + 0.5 * s - qq.array()) + kd * (0.5 * c - vv.array());
    if (variant == Variant::RneaAba) {
      tau = pinocchio::rnea(model, dl, qq, vv, a);                     // the law
      out = pinocchio::aba(model, dp, qq, vv, tau);                    // the plant
    } else {
      pinocchio::crba(model, dl, qq);                                  // the law: M a + b
      dl.M.triangularView<Eigen::StrictlyLower>() = dl.M.transpose().triangularView<Eigen::StrictlyLower>();
      tau.noalias() = dl.M * a;
      tau += pinocchio::nonLinearEffects(model, dl, qq, vv);
      pinocchio::crba(model, dp, qq);                                  // the plant
      out = tau - pinocchio::nonLinearEffects(model, dp, qq, vv);
      pinocchio::cholesky::decompose(model, dp);
      pinocchio::cholesky::solve(model, dp, out);
    }
  }

  // RK4 from rest at q0 over steps of h; the final q in this->q
  void run(long steps, double h) {
    q = q0;
    v.setZero();
    const double h2 = 0.5 * h, h6 = h / 6.0;
    for (long k = 0; k < steps; ++k) {
      const double t = k * h;
      acc(t, q, v, k1);
      qs = q + h2 * v; w2 = v + h2 * k1;
      acc(t + h2, qs, w2, k2);
      qs = q + h2 * w2; w3 = v + h2 * k2;
      acc(t + h2, qs, w3, k3);
      qs = q + h * w3; w4 = v + h * k3;
      acc(t + h, qs, w4, k4);
      q += h6 * (v + 2.0 * (w2 + w3) + w4);
      v += h6 * (k1 + 2.0 * (k2 + k3) + k4);
    }
  }
};

double track_error(const VectorXd & q, const VectorXd & q0, double T) {
  return (q - (q0.array() + 0.5 * std::sin(T)).matrix()).norm();
}

std::string json_list(const VectorXd & x) {
  std::ostringstream o;
  o.precision(17);
  o << "[";
  for (int i = 0; i < x.size(); ++i) o << (i ? ", " : "") << x[i];
  o << "]";
  return o.str();
}

const char * variant_name(Variant v) {
  return v == Variant::RneaAba ? "rnea (law) + aba (plant)"
                               : "crba + nonLinearEffects (law) + crba + nonLinearEffects + "
                                 "cholesky::decompose/solve (plant)";
}

}  // namespace

int main(int argc, char ** argv) {
  try {
    if (argc < 2) throw std::runtime_error("usage: w2_pinocchio w2|w3 --urdf FILE ...");
    const std::string mode = argv[1];
    std::map<std::string, std::string> opt = {
        {"T", mode == "w3" ? "2" : "10"}, {"dt", "1e-3"}, {"kp", "100"}, {"kd", "20"},
        {"repeats", mode == "w3" ? "3" : "5"}, {"variants", "rnea_aba,crba_chol"},
        {"batch", "1000"}, {"kp-lo", "50"}, {"kp-hi", "200"}, {"threads", "1,2"},
        {"gravity", "0,0,-9.81"}, {"mtest", ""}};
    for (int i = 2; i + 1 < argc; i += 2) {
      std::string key = argv[i];
      if (key.rfind("--", 0) != 0) throw std::runtime_error("expected --option, got " + key);
      opt[key.substr(2)] = argv[i + 1];
    }
    if (!opt.count("urdf") || !opt.count("q0")) throw std::runtime_error("--urdf and --q0 are required");
    std::string exe = argv[0];
    const std::string exe_dir = exe.find('/') == std::string::npos ? "." : exe.substr(0, exe.rfind('/'));
    const Model model = build_model(exe_dir, opt["urdf"], parse_list(opt["gravity"]));
    const std::vector<double> q0v = parse_list(opt["q0"]);
    if ((int)q0v.size() != model.nv)
      throw std::runtime_error("--q0 has " + std::to_string(q0v.size()) + " entries, the model " +
                               std::to_string(model.nv) + " joints");
    const VectorXd q0 = Eigen::Map<const VectorXd>(q0v.data(), q0v.size());
    const double T = std::stod(opt["T"]), dt = std::stod(opt["dt"]);
    const double kp = std::stod(opt["kp"]), kd = std::stod(opt["kd"]);
    const int repeats = std::stoi(opt["repeats"]);
    const long steps = std::lround(T / dt);
    const double h = T / steps;
    std::printf("{\"event\": \"model\", \"nq\": %d, \"nv\": %d, \"njoints\": %d, \"eigen\": \"%d.%d.%d\", "
                "\"pinocchio\": \"%s\"", model.nq, model.nv, model.njoints, EIGEN_WORLD_VERSION,
                EIGEN_MAJOR_VERSION, EIGEN_MINOR_VERSION, PINOCCHIO_VERSION);
    if (!opt["mtest"].empty()) {  // M(q) at a test configuration, for the same-model check
      const std::vector<double> qt = parse_list(opt["mtest"]);
      Data d(model);
      pinocchio::crba(model, d, Eigen::Map<const VectorXd>(qt.data(), qt.size()));
      d.M.triangularView<Eigen::StrictlyLower>() = d.M.transpose().triangularView<Eigen::StrictlyLower>();
      std::printf(", \"M_test\": [");
      for (int r = 0; r < model.nv; ++r)
        std::printf("%s%s", r ? ", " : "", json_list(d.M.row(r).transpose()).c_str());
      std::printf("]");
    }
    std::printf("}\n");

    if (mode == "w2") {
      std::stringstream names(opt["variants"]);
      std::string name;
      while (std::getline(names, name, ',')) {
        if (name != "rnea_aba" && name != "crba_chol")
          throw std::runtime_error("--variants: rnea_aba or crba_chol, not " + name);
        const bool vv = name == "crba_chol";
        const Variant var = vv ? Variant::CrbaChol : Variant::RneaAba;
        Loop loop(model, var, q0, kp, kd);
        loop.run(std::min<long>(steps, 200), h);  // warm up
        double best = std::numeric_limits<double>::infinity(), best_cpu = 0.0;
        std::vector<double> walls;
        for (int r = 0; r < repeats; ++r) {
          const double c0 = cpu_now(), t0 = wall_now();
          loop.run(steps, h);
          const double t1 = wall_now(), c1 = cpu_now();
          walls.push_back(t1 - t0);
          if (t1 - t0 < best) best = t1 - t0, best_cpu = c1 - c0;
        }
        std::printf("{\"event\": \"w2\", \"variant\": \"%s\", \"method\": \"%s\", \"sim_time\": %.17g, "
                    "\"steps\": %ld, \"repeats\": %d, \"wall_s\": %.9g, \"cpu_s\": %.9g, "
                    "\"ns_per_step\": %.6g, \"walls\": %s, \"final_err\": %.6g, \"q_final\": %s}\n",
                    name.c_str(), variant_name(var), T, steps, repeats, best,
                    best_cpu, 1e9 * best / steps,
                    json_list(Eigen::Map<VectorXd>(walls.data(), walls.size())).c_str(),
                    track_error(loop.q, q0, T), json_list(loop.q).c_str());
      }
    } else if (mode == "w3") {
      const int B = std::stoi(opt["batch"]);
      const double lo = std::stod(opt["kp-lo"]), hi = std::stod(opt["kp-hi"]);
      for (double ntd : parse_list(opt["threads"])) {
        const int nt = (int)ntd;
        std::vector<double> errs(B);
        int team = 0;  // the threads OpenMP actually ran
        double best = std::numeric_limits<double>::infinity(), best_cpu = 0.0;
        for (int r = 0; r <= repeats; ++r) {  // round 0 warms up on a short run
          const long st = r == 0 ? std::min<long>(steps, 20) : steps;
          const double c0 = cpu_now(), t0 = wall_now();
#pragma omp parallel num_threads(nt)
          {
            Loop loop(model, Variant::RneaAba, q0, kp, kd);
#pragma omp single
            team = omp_get_num_threads();
#pragma omp for schedule(static)
            for (int b = 0; b < B; ++b) {
              loop.kp = B > 1 ? lo + (hi - lo) * b / (B - 1) : lo;
              loop.run(st, h);
              errs[b] = track_error(loop.q, q0, st * h);
            }
          }
          const double t1 = wall_now(), c1 = cpu_now();
          if (r > 0 && t1 - t0 < best) best = t1 - t0, best_cpu = c1 - c0;
        }
        double emax = 0.0;
        for (double e : errs) emax = std::max(emax, e);
        std::printf("{\"event\": \"w3\", \"threads\": %d, \"team\": %d, \"batch\": %d, \"sim_time\": %.17g, "
                    "\"method\": \"%s, member after member, OpenMP static schedule over members\", "
                    "\"repeats\": %d, \"wall_s\": %.9g, \"cpu_s\": %.9g, \"robot_steps_per_s\": %.6g, "
                    "\"max_final_err\": %.6g}\n",
                    nt, team, B, T, variant_name(Variant::RneaAba), repeats, best, best_cpu,
                    (double)B * steps / best, emax);
      }
    } else {
      throw std::runtime_error("mode is w2 or w3, not " + mode);
    }
  } catch (const std::exception & e) {
    std::printf("{\"event\": \"error\", \"error\": \"%s\"}\n", e.what());
    return 2;
  }
  return 0;
}
