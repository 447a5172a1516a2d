// Pinocchio speed reference for trocar's Rust robot model.
//
//   pinocchio_bench <robot.urdf> <tip_frame> [--batches N] [--seed S] [--dump]
//
// Loads the URDF with Pinocchio's parser (fixed base), draws 1000 random
// configurations (q uniform in the position limits, continuous joints as an
// angle in [-pi, pi], qd in +-velocity limit, qdd in +-5, tau in +-0.5 effort
// limit; std::mt19937_64 with a fixed seed) and times each operation cycling
// through them.  One batch = 1000 calls; the per-call time of each batch is a
// sample; median / p10 / p90 over batches are printed as JSON on stdout.
//
// The algorithm templates are instantiated in this translation unit (no
// PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION), so they are compiled with this
// file's -O3 -march=native; only the URDF parser comes from the wheel's
// libpinocchio_parsers.so.

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <random>
#include <string>
#include <vector>

namespace pin = pinocchio;
using Clock = std::chrono::steady_clock;

template<typename T>
inline void do_not_optimize(T const & value)
{
  asm volatile("" : : "r,m"(value) : "memory");
}
inline void clobber()
{
  asm volatile("" : : : "memory");
}

struct Stats
{
  double median, p10, p90;
};

static double quantile(std::vector<double> v, double p)
{
  std::sort(v.begin(), v.end());
  const double pos = p * (v.size() - 1);
  const size_t i = static_cast<size_t>(std::floor(pos));
  const size_t j = std::min(i + 1, v.size() - 1);
  return v[i] + (pos - i) * (v[j] - v[i]);
}

// Times `body(k)` for k cycling over the `ncfg` configurations.
template<typename F>
static Stats time_it(F && body, size_t ncfg, int batches, int warmup_batches)
{
  const size_t per_batch = ncfg;
  std::vector<double> ns;
  ns.reserve(batches);
  for (int b = -warmup_batches; b < batches; ++b)
  {
    const auto t0 = Clock::now();
    for (size_t k = 0; k < per_batch; ++k)
    {
      body(k);
      clobber();
    }
    const auto t1 = Clock::now();
    if (b >= 0)
      ns.push_back(std::chrono::duration<double, std::nano>(t1 - t0).count() / per_batch);
  }
  return {quantile(ns, 0.5), quantile(ns, 0.1), quantile(ns, 0.9)};
}

int main(int argc, char ** argv)
{
  if (argc < 3)
  {
    std::cerr << "usage: " << argv[0] << " <robot.urdf> <tip_frame> [--batches N] [--seed S] [--dump]\n";
    return 2;
  }
  const std::string urdf = argv[1];
  const std::string tip = argv[2];
  int batches = 300;
  unsigned long seed = 42;
  bool dump = false;
  for (int i = 3; i < argc; ++i)
  {
    std::string a = argv[i];
    if (a == "--batches" && i + 1 < argc)
      batches = std::atoi(argv[++i]);
    else if (a == "--seed" && i + 1 < argc)
      seed = std::strtoul(argv[++i], nullptr, 10);
    else if (a == "--dump")
      dump = true;
    else
    {
      std::cerr << "unknown argument " << a << "\n";
      return 2;
    }
  }

  pin::Model model;
  pin::urdf::buildModel(urdf, model);
  if (!model.existFrame(tip))
  {
    std::cerr << "tip frame '" << tip << "' not in model\n";
    return 1;
  }
  const pin::FrameIndex fid = model.getFrameId(tip);
  pin::Data data(model);

  // ---- random inputs ----------------------------------------------------
  const size_t NCFG = 1000;
  std::mt19937_64 rng(seed);
  auto uni = [&rng](double lo, double hi) {
    return std::uniform_real_distribution<double>(lo, hi)(rng);
  };
  std::vector<Eigen::VectorXd> Q, V, A, T;
  for (size_t k = 0; k < NCFG; ++k)
  {
    Eigen::VectorXd q(model.nq), v(model.nv), a(model.nv), tau(model.nv);
    for (pin::JointIndex j = 1; j < (pin::JointIndex)model.njoints; ++j)
    {
      const auto & jm = model.joints[j];
      const int iq = jm.idx_q(), iv = jm.idx_v();
      if (jm.nq() == 2 && jm.nv() == 1)
      { // continuous (revolute unbounded)
        const double th = uni(-M_PI, M_PI);
        q[iq] = std::cos(th);
        q[iq + 1] = std::sin(th);
      }
      else if (jm.nq() == 1 && jm.nv() == 1)
      {
        q[iq] = uni(model.lowerPositionLimit[iq], model.upperPositionLimit[iq]);
      }
      else
      {
        std::cerr << "unsupported joint " << model.names[j] << "\n";
        return 1;
      }
      v[iv] = uni(-model.upperVelocityLimit[iv], model.upperVelocityLimit[iv]);
      a[iv] = uni(-5.0, 5.0);
      tau[iv] = uni(-0.5 * model.upperEffortLimit[iv], 0.5 * model.upperEffortLimit[iv]);
    }
    Q.push_back(q);
    V.push_back(v);
    A.push_back(a);
    T.push_back(tau);
  }

  if (dump)
  { // first configuration and a few results, to cross-check against Python
    std::cerr.precision(17);
    std::cerr << "q0 = [" << Q[0].transpose() << "]\nv0 = [" << V[0].transpose() << "]\na0 = ["
              << A[0].transpose() << "]\ntau0 = [" << T[0].transpose() << "]\n";
    std::cerr << "rnea = [" << pin::rnea(model, data, Q[0], V[0], A[0]).transpose() << "]\n";
    std::cerr << "aba = [" << pin::aba(model, data, Q[0], V[0], T[0]).transpose() << "]\n";
    pin::forwardKinematics(model, data, Q[0]);
    pin::updateFramePlacements(model, data);
    std::cerr << "tip =\n" << data.oMf[fid].toHomogeneousMatrix() << "\n";
  }

  pin::Data::Matrix6x J(6, model.nv);
  double sink = 0.0;
  const int warm = std::max(5, batches / 20);

  auto fk_jac = time_it(
    [&](size_t k) {
      const auto & q = Q[k];
      do_not_optimize(q);
      pin::forwardKinematics(model, data, q);
      pin::updateFramePlacements(model, data);
      J.setZero();
      pin::computeFrameJacobian(model, data, q, fid, pin::LOCAL_WORLD_ALIGNED, J);
      do_not_optimize(J(0, 0));
      do_not_optimize(data.oMf[fid].translation()[0]);
    },
    NCFG, batches, warm);
  sink += J(0, 0);

  auto jac_only = time_it(
    [&](size_t k) {
      const auto & q = Q[k];
      do_not_optimize(q);
      J.setZero();
      pin::computeFrameJacobian(model, data, q, fid, pin::LOCAL_WORLD_ALIGNED, J);
      do_not_optimize(J(0, 0));
    },
    NCFG, batches, warm);

  auto rnea = time_it(
    [&](size_t k) {
      do_not_optimize(Q[k]);
      const auto & tau = pin::rnea(model, data, Q[k], V[k], A[k]);
      do_not_optimize(tau[0]);
    },
    NCFG, batches, warm);
  sink += data.tau[0];

  auto crba_local = time_it(
    [&](size_t k) {
      do_not_optimize(Q[k]);
      const auto & M = pin::crba(model, data, Q[k], pin::Convention::LOCAL);
      do_not_optimize(M(0, 0));
    },
    NCFG, batches, warm);
  auto crba_world = time_it(
    [&](size_t k) {
      do_not_optimize(Q[k]);
      const auto & M = pin::crba(model, data, Q[k], pin::Convention::WORLD);
      do_not_optimize(M(0, 0));
    },
    NCFG, batches, warm);
  // crba fills only the upper triangle; this variant also symmetrises (what
  // the Rust side returns).
  const bool world_faster = crba_world.median < crba_local.median;
  const pin::Convention crba_conv = world_faster ? pin::Convention::WORLD : pin::Convention::LOCAL;
  auto crba_sym = time_it(
    [&](size_t k) {
      do_not_optimize(Q[k]);
      pin::crba(model, data, Q[k], crba_conv);
      data.M.triangularView<Eigen::StrictlyLower>() =
        data.M.transpose().triangularView<Eigen::StrictlyLower>();
      do_not_optimize(data.M(model.nv - 1, 0));
    },
    NCFG, batches, warm);
  sink += data.M(0, 0);

  auto coriolis = time_it(
    [&](size_t k) {
      do_not_optimize(Q[k]);
      const auto & C = pin::computeCoriolisMatrix(model, data, Q[k], V[k]);
      do_not_optimize(C(0, 0));
    },
    NCFG, batches, warm);
  sink += data.C(0, 0);

  auto aba_local = time_it(
    [&](size_t k) {
      do_not_optimize(Q[k]);
      const auto & ddq = pin::aba(model, data, Q[k], V[k], T[k], pin::Convention::LOCAL);
      do_not_optimize(ddq[0]);
    },
    NCFG, batches, warm);
  auto aba_world = time_it(
    [&](size_t k) {
      do_not_optimize(Q[k]);
      const auto & ddq = pin::aba(model, data, Q[k], V[k], T[k], pin::Convention::WORLD);
      do_not_optimize(ddq[0]);
    },
    NCFG, batches, warm);
  sink += data.ddq[0];
  const bool aba_world_faster = aba_world.median < aba_local.median;

  auto nle = time_it(
    [&](size_t k) {
      do_not_optimize(Q[k]);
      const auto & h = pin::nonLinearEffects(model, data, Q[k], V[k]);
      do_not_optimize(h[0]);
    },
    NCFG, batches, warm);
  sink += data.nle[0];

  auto emit = [](const char * name, const Stats & s, bool last = false) {
    std::printf(
      "  \"%s\": {\"median_ns\": %.1f, \"p10_ns\": %.1f, \"p90_ns\": %.1f}%s\n", name, s.median,
      s.p10, s.p90, last ? "" : ",");
  };
  const Stats & crba_best = world_faster ? crba_world : crba_local;
  const Stats & aba_best = aba_world_faster ? aba_world : aba_local;
  std::printf("{\n");
  std::printf(
    "  \"meta\": {\"pinocchio\": \"%s\", \"urdf\": \"%s\", \"tip\": \"%s\", \"nq\": %d, \"nv\": %d, "
    "\"configs\": %zu, \"batches\": %d, \"calls_per_batch\": %zu, \"seed\": %lu, "
    "\"crba_convention\": \"%s\", \"aba_convention\": \"%s\", \"checksum\": %.6g},\n",
    PINOCCHIO_VERSION, urdf.c_str(), tip.c_str(), model.nq, model.nv, NCFG, batches, NCFG, seed,
    world_faster ? "WORLD" : "LOCAL", aba_world_faster ? "WORLD" : "LOCAL", sink);
  emit("fk_jacobian_tip", fk_jac);
  emit("rnea", rnea);
  emit("crba", crba_best);
  emit("coriolis_matrix", coriolis);
  emit("aba", aba_best);
  emit("nle", nle);
  emit("frame_jacobian_only", jac_only);
  emit("crba_local", crba_local);
  emit("crba_world", crba_world);
  emit("crba_symmetrised", crba_sym);
  emit("aba_local", aba_local);
  emit("aba_world", aba_world, true);
  std::printf("}\n");
  return 0;
}
