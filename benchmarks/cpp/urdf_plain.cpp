// Parse a URDF with Pinocchio's own parser (libpinocchio_parsers of the wheel) and print its
// joints as plain numbers, one line per joint:
//
//   name parent kind(R|P) axis[3] R[9] (row-major) p[3] mass lever[3] I[9] (about the COM)
//
// (placement in the parent joint's frame; the body's inertia with its fixed children merged,
// as the parser leaves it). Built with the wheel's default flags and run as its own process:
// the timed loops of w2_pinocchio.cpp are built with -march=native, where Eigen's alignment,
// and so the layout of Pinocchio's types, differ from the libraries' (one process holding
// both would mix the two layouts).
#include <cstdio>
#include <stdexcept>

#include "pinocchio/multibody.hpp"
#include "pinocchio/parsers/urdf.hpp"

int main(int argc, char ** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: urdf_plain FILE.urdf\n");
    return 2;
  }
  try {
    pinocchio::Model model;
    pinocchio::urdf::buildModel(argv[1], model);
    const Eigen::VectorXd q0 = Eigen::VectorXd::Zero(model.nq);
    for (pinocchio::JointIndex j = 1; j < (pinocchio::JointIndex)model.njoints; ++j) {
      const auto & jm = model.joints[j];
      if (jm.nq() != 1 || jm.nv() != 1)
        throw std::runtime_error("joint " + model.names[j] + " (" + jm.shortname() +
                                 ") has more than one degree of freedom");
      auto jd = jm.createData();
      jm.calc(jd, q0);
      const Eigen::Matrix<double, 6, 1> S = jd.S().matrix().col(0);
      const bool revolute = S.tail<3>().norm() > 0.5;
      const Eigen::Vector3d ax = revolute ? Eigen::Vector3d(S.tail<3>()) : Eigen::Vector3d(S.head<3>());
      const auto & M = model.jointPlacements[j];
      const auto & Y = model.inertias[j];
      std::printf("%s %d %c", model.names[j].c_str(), (int)model.parents[j], revolute ? 'R' : 'P');
      for (int r = 0; r < 3; ++r) std::printf(" %.17g", ax[r]);
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) std::printf(" %.17g", M.rotation()(r, c));
      for (int r = 0; r < 3; ++r) std::printf(" %.17g", M.translation()[r]);
      std::printf(" %.17g", Y.mass());
      for (int r = 0; r < 3; ++r) std::printf(" %.17g", Y.lever()[r]);
      const Eigen::Matrix3d I = Y.inertia().matrix();
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) std::printf(" %.17g", I(r, c));
      std::printf("\n");
    }
  } catch (const std::exception & e) {
    std::fprintf(stderr, "urdf_plain: %s\n", e.what());
    return 1;
  }
  return 0;
}
