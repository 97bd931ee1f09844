/// @file problem.cpp
/// The residual terms of one alignment and the passes over them (see problem.hpp).
#include "densevo/optim/problem.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace densevo {

namespace {

[[noreturn]] void bad(const std::string& what) { throw std::invalid_argument(what); }

/// Depth residual scale (m) below which the depth term carries no information (far below the
/// millimetre noise of RGB-D depth): both frames then carry the same depth image (a depth image
/// associated with two colour images, as in TUM lists made by nearest timestamp), and the
/// collapsed scale would weight the term without bound.
constexpr float kMinInformativeDepthSigma = 1e-4f;

/// Smallest 1 - rho^2 of the brightness block, rho = H_aa(0,1) / sqrt(H_aa(0,0) H_aa(1,1)): the
/// weighted variance of the reference intensities over their weighted mean square. Below it
/// the intensities are nearly uniform and gain and offset cannot be told apart.
constexpr double kMinBrightnessSeparation = 1e-3;

/// The 1/sigma of the first pass of iterateStudentTScale started at `sigma` (0 when the
/// estimator is not the t iteration).
float firstScaleInv(float sigma, const ScaleOptions& so) {
  if (so.type != ScaleEstimator::StudentT) return 0.f;
  return static_cast<float>(1.0 / std::max(static_cast<double>(sigma), static_cast<double>(so.min_sigma)));
}

}  // namespace

std::vector<TermSpec> registeredTerms(const AlignOptions& o) {
  std::vector<TermSpec> terms;
  if (o.joint_depth) {
    // The combined photometric + depth error of DVO-SLAM (Kerl et al., IROS 2013): one term, a
    // bivariate t with a jointly estimated 2x2 scale (residuals_joint.hpp).
    TermSpec joint;
    joint.term = std::make_shared<PhotometricDepthResidual>(o.joint_depth_stride, o.joint_max_depth_slope);
    joint.weight = RobustWeight{WeightFunction::StudentT, o.joint_nu};
    joint.scale = o.scale;
    joint.scale.nu = o.joint_nu;
    joint.min_informative_sigma = kMinInformativeDepthSigma;
    joint.needs_depth = true;
    joint.adds_depth_points = o.joint_depth_points;
    joint.row2_information = o.joint_depth_information;
    terms.push_back(joint);
    return terms;
  }
  // The lecture's photometric term (Kerl et al., ICRA 2013): the primary term.
  TermSpec photo;
  photo.term = std::make_shared<PhotometricResidual>();
  photo.weight = o.weight;
  photo.scale = o.scale;
  terms.push_back(photo);
  // The geometric term (Kerl et al., IROS 2013), weighted by geometric_weight.
  if (o.geometric_weight > 0) {
    TermSpec depth;
    depth.term = std::make_shared<DepthResidual>();
    depth.weight = o.depth_weight;
    depth.scale = o.depth_scale;
    depth.term_weight = o.geometric_weight;
    depth.min_residuals = 6;
    depth.min_informative_sigma = kMinInformativeDepthSigma;
    depth.needs_depth = true;
    terms.push_back(depth);
  }
  return terms;
}

// ---- Work buffers ----------------------------------------------------------------------------

/// Buffers of one alignment, sized for the largest level seen. Kept between alignments on the
/// same thread (see Lease): at 640x480 they hold several MB, and allocating them afresh for
/// every frame costs page faults comparable to a whole level's evaluation.
struct AlignmentProblem::Workspace {
  std::vector<ResidualBuffer> bufs;  // one per row of every term
  std::vector<float> scratch, gathered, gathered2;
  std::vector<float> score_i, score_z;  // score weights of a two-row term
  std::vector<double> sums4;            // per-chunk sums of the bivariate scale pass
  CovarianceWorkspace covariance;
};

/// Takes a Workspace from the calling thread's free list (or makes one) and returns it there
/// when destroyed; concurrent problems each hold their own. At most two are kept per thread.
class AlignmentProblem::Lease {
 public:
  Lease() {
    auto& pool = freeList();
    if (pool.empty()) {
      ws_ = std::make_unique<Workspace>();
    } else {
      ws_ = std::move(pool.back());
      pool.pop_back();
    }
  }
  ~Lease() {
    auto& pool = freeList();
    if (pool.size() < 2) pool.push_back(std::move(ws_));
  }
  Lease(const Lease&) = delete;
  Lease& operator=(const Lease&) = delete;
  Workspace& get() { return *ws_; }

 private:
  static std::vector<std::unique_ptr<Workspace>>& freeList() {
    thread_local std::vector<std::unique_ptr<Workspace>> pool;
    return pool;
  }
  std::unique_ptr<Workspace> ws_;
};

// ---- Set-up ------------------------------------------------------------------------------------

AlignmentProblem::AlignmentProblem(const RgbdFrame& r, const RgbdFrame& c, const AlignOptions& o)
    : AlignmentProblem(r, c, o, registeredTerms(o)) {}

AlignmentProblem::AlignmentProblem(const RgbdFrame& r, const RgbdFrame& c, const AlignOptions& o,
                                   std::vector<TermSpec> specs)
    : ref_(r), cur_(c), opt_(o), lease_(new Lease) {
  opt_.validate();
  if (r.width() != c.width() || r.height() != c.height())
    bad("current: frame size " + std::to_string(c.width()) + "x" + std::to_string(c.height()) +
        " differs from the reference frame's " + std::to_string(r.width()) + "x" + std::to_string(r.height()));
  if (opt_.levels > r.maxLevels())
    bad("levels: a " + std::to_string(r.width()) + "x" + std::to_string(r.height()) + " frame allows at most " +
        std::to_string(r.maxLevels()) + ", got " + std::to_string(opt_.levels));
  if (specs.empty()) bad("terms: expected at least one residual term");
  Workspace& ws = lease_->get();
  std::size_t rows = 0;
  for (const TermSpec& sp : specs) rows += sp.term && sp.term->rows() == 2 ? 2 : 1;
  if (ws.bufs.size() < rows) ws.bufs.resize(rows);
  std::size_t next_buf = 0;
  chunks_.threads = opt_.threads;
  chunk_sum_.assign(chunks_.count, 0.0);
  for (std::size_t i = 0; i < specs.size(); ++i) {
    TermState t;
    t.spec = std::move(specs[i]);
    if (!t.spec.term) bad("terms[" + std::to_string(i) + "]: expected a residual term");
    t.spec.weight.validate();
    // The Student-t scale and weight describe one distribution: use the weight's nu.
    if (t.spec.weight.type == WeightFunction::StudentT) t.spec.scale.nu = t.spec.weight.param;
    t.buf = &ws.bufs[next_buf++];
    t.buf->count = 0;
    if (t.spec.term->rows() == 2) {
      t.buf2 = &ws.bufs[next_buf++];
      t.buf2->count = 0;
    } else if (t.spec.term->rows() != 1) {
      bad("terms[" + std::to_string(i) + "]: expected a term of 1 or 2 rows");
    }
    t.count.assign(chunks_.count, 0);
    t.cost.assign(chunks_.count, 0.0);
    t.scale_pass.assign(chunks_.count, 0.0);
    terms_.push_back(std::move(t));
  }
  // The brightness model acts on the photometric residual (row) of the primary term.
  if (opt_.brightness != Brightness::None && terms_.front().spec.term->photometricRow()) {
    ctx_.brightness = true;
    brightness_status_ = BrightnessStatus::Estimated;
  }
}

AlignmentProblem::~AlignmentProblem() = default;

bool AlignmentProblem::needsDepth() const {
  for (const TermState& t : terms_)
    if (t.active && t.spec.needs_depth) return true;
  return false;
}

TermState* AlignmentProblem::find(const std::string& name) {
  for (TermState& t : terms_)
    if (name == t.spec.term->name()) return &t;
  return nullptr;
}

void AlignmentProblem::setLevel(int l) {
  level_ = l;
  const bool depth = needsDepth();
  bool depth_points = false;
  for (const TermState& t : terms_)
    if (t.active && t.spec.needs_depth && t.spec.adds_depth_points) depth_points = true;
  const PinholeCamera cam = ref_.levelCamera(l);
  ctx_.ref = &ref_.referencePoints(l, opt_.selectionAt(l, depth_points));
  ctx_.cur_intensity = &cur_.intensityGradient(l);
  ctx_.cur_depth = depth ? &cur_.depthGradient(l) : nullptr;
  ctx_.fx = static_cast<float>(cam.fx());
  ctx_.fy = static_cast<float>(cam.fy());
  ctx_.cx = static_cast<float>(cam.cx());
  ctx_.cy = static_cast<float>(cam.cy());
  ctx_.min_depth = std::max(cur_.options().min_depth, 1e-3f);
  const std::size_t n = ctx_.ref->size();
  for (TermState& t : terms_)
    if (t.active) {
      t.buf->reserve(n, ctx_.brightness && &t == &terms_.front());
      if (t.buf2) t.buf2->reserve(n);
    }
  chunks_.split(n);
}

// ---- Affine brightness -------------------------------------------------------------------------

void AlignmentProblem::setBrightness(const Eigen::Vector2d& ab) {
  ctx_.gain = static_cast<float>(ab(0));
  ctx_.offset = static_cast<float>(ab(1));
}

Eigen::Vector2d AlignmentProblem::brightnessStep(const Eigen::Matrix<double, 6, 1>& delta) const {
  if (!estimatesBrightness()) return Eigen::Vector2d::Zero();
  return -H_aa_inv_ * (b_a_ + H_pa_.transpose() * delta);
}

bool AlignmentProblem::matchBrightnessMoments(const SE3d& T) {
  const TermState& t = terms_.front();
  if (!ctx_.brightness || t.total < 2) return false;
  if (opt_.brightness == Brightness::Auto && !exposureChanged(T)) {
    // No exposure change to compensate: two more unknowns would only fit the noise. The
    // residuals of the last evaluate (gain 1, offset 0) stay valid.
    dropBrightness(BrightnessStatus::Unchanged);
    return false;
  }
  // I2 = gain I1 + offset - r at the residuals' positions; sums in double.
  double s1 = 0, s11 = 0, s2 = 0, s22 = 0;
  for (int k = 0; k < chunks_.count; ++k) {
    const float* r = t.buf->r.data() + chunks_.begin[k];
    const float* i1 = t.buf->i1.data() + chunks_.begin[k];
    for (std::size_t i = 0; i < t.count[k]; ++i) {
      const double a = i1[i];
      const double b = static_cast<double>(ctx_.gain) * a + static_cast<double>(ctx_.offset) - r[i];
      s1 += a;
      s11 += a * a;
      s2 += b;
      s22 += b * b;
    }
  }
  const double n = static_cast<double>(t.total);
  const double m1 = s1 / n, m2 = s2 / n;
  const double v1 = s11 / n - m1 * m1, v2 = s22 / n - m2 * m2;
  if (!(v1 > 1e-8 && v2 > 1e-8)) return false;
  const double gain = std::sqrt(v2 / v1);
  const Eigen::Vector2d ab(gain, m2 - gain * m1);
  if (!brightnessPlausible(ab)) {
    // The images differ by more than a plausible exposure change: no brightness model.
    dropBrightness(BrightnessStatus::OutOfRange);
    return false;
  }
  setBrightness(ab);
  return true;
}

bool AlignmentProblem::exposureChanged(const SE3d& T) const {
  // The moments of the part of the scene both images see: every reference pixel of the level
  // with depth, moved by T and compared with the current image's pixel it lands on (nearest).
  // Not the residuals' positions: those are the reference's high-gradient pixels and, at the
  // coarsest level, the current image's values next to them before the alignment, whose
  // spreads differed by 12 % on a rendered pair of equal exposure. Not the whole images either:
  // their moments change with the view (wider baselines, keyframes, loop closures).
  const Image<float>& I1 = ref_.intensity(level_);
  const Image<float>& Z1 = ref_.depth(level_);
  const Image<float>& I2 = cur_.intensity(level_);
  const PinholeCamera cam = ref_.levelCamera(level_);
  const int w = I2.width(), h = I2.height();
  double n = 0, s1 = 0, s11 = 0, s2 = 0, s22 = 0;
  for (int v = 0; v < Z1.height(); ++v)
    for (int u = 0; u < Z1.width(); ++u) {
      const double z = Z1(u, v), a = I1(u, v);
      if (!(z > 0) || !std::isfinite(z) || !std::isfinite(a)) continue;
      Eigen::Vector2d uv;
      if (!cam.project(Eigen::Vector3d(T * cam.unproject(u, v, z)), &uv)) continue;
      const double uq = std::nearbyint(uv.x()), vq = std::nearbyint(uv.y());
      if (!(uq >= 0 && uq <= w - 1 && vq >= 0 && vq <= h - 1)) continue;
      const double b = I2(static_cast<int>(uq), static_cast<int>(vq));
      if (!std::isfinite(b)) continue;
      n += 1;
      s1 += a;
      s11 += a * a;
      s2 += b;
      s22 += b * b;
    }
  if (n < 100) return true;  // too little overlap to tell: keep the model (and its guards)
  const double m1 = s1 / n, m2 = s2 / n;
  const double sd1 = std::sqrt(std::max(0.0, s11 / n - m1 * m1)), sd2 = std::sqrt(std::max(0.0, s22 / n - m2 * m2));
  if (std::abs(m2 - m1) >= opt_.brightness_auto_mean) return true;
  return sd1 > 1e-6 && sd2 > 1e-6 && std::abs(std::log(sd2 / sd1)) >= opt_.brightness_auto_gain;
}

bool AlignmentProblem::brightnessPlausible(const Eigen::Vector2d& ab) const {
  const double g = opt_.brightness_max_gain;
  return ab.allFinite() && ab(0) >= 1.0 / g && ab(0) <= g && std::abs(ab(1)) < 1.0;
}

void AlignmentProblem::setBrightnessSolve(bool solve) {
  brightness_solve_ = solve;
  H_pa_.setZero();
  H_aa_inv_.setZero();
  b_a_.setZero();
}

void AlignmentProblem::dropBrightness(BrightnessStatus why) {
  ctx_.brightness = false;
  brightness_solve_ = false;
  ctx_.gain = 1.f;
  ctx_.offset = 0.f;
  brightness_status_ = why;
  H_pa_.setZero();
  H_aa_inv_.setZero();
  b_a_.setZero();
}

void AlignmentProblem::resetScales() {
  for (TermState& t : terms_) {
    t.sigma = -1.f;
    t.sigma2 = -1.f;
    // A dropped depth row stays dropped for the rest of the alignment (as a dropped term).
    const bool depth = t.joint.depth;
    t.joint = BivariateScale();
    t.joint.depth = depth;
  }
}

// ---- Passes ------------------------------------------------------------------------------------

void AlignmentProblem::evaluate(const SE3d& T, bool frozen) {
  const Eigen::Matrix3f R = T.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = T.translation().cast<float>();
  std::fill(std::begin(pending_), std::end(pending_), 0.f);
  for (TermState& term : terms_)
    term.fused_inv = frozen && term.sigma > 0 && !term.twoRows() ? firstScaleInv(term.sigma, term.spec.scale) : 0.f;
  chunks_.run([&](int k) {
    const std::size_t b = chunks_.begin[k];
    for (TermState& term : terms_) {
      if (!term.active) continue;
      ResidualBuffer& buf = *term.buf;
      if (term.twoRows()) {
        ResidualBuffer* rows[2] = {term.buf, term.buf2};
        const std::size_t n = term.spec.term->evaluateRows(ctx_, R, t, b, chunks_.end[k], rows, b);
        term.count[k] = n;
        if (frozen && term.joint.valid())
          term.cost[k] = bivariateCost(buf.r.data() + b, term.buf2->r.data() + b, n,
                                       whitening(discountDepth(term.joint, term.spec.row2_information)),
                                       term.spec.scale.nu, term.spec.term_weight);
        continue;
      }
      const std::size_t n = term.spec.term->evaluate(ctx_, R, t, b, chunks_.end[k], buf, b);
      term.count[k] = n;
      if (frozen && term.sigma > 0)
        term.cost[k] = robustCost(buf.r.data() + b, n, term.sigma, term.spec.weight, term.spec.term_weight);
      if (term.fused_inv > 0)
        term.scale_pass[k] = studentTScalePass(buf.r.data() + b, n, term.fused_inv, term.spec.scale.nu);
    }
  });
  for (TermState& term : terms_) {
    term.total = 0;
    if (!term.active) continue;
    for (int k = 0; k < chunks_.count; ++k) term.total += term.count[k];
    term.buf->count = term.total;
  }
}

float AlignmentProblem::estimateSigma(TermState& t) {
  Workspace& ws = lease_->get();
  const ScaleOptions& so = t.spec.scale;
  const ResidualBuffer& buf = *t.buf;
  // The residual values of all segments, contiguous (for the start of the scale iteration and
  // the MAD estimate, which need order statistics).
  auto gather = [&]() -> const float* {
    ws.gathered.resize(t.total);
    std::size_t n = 0;
    for (int k = 0; k < chunks_.count; ++k) {
      std::copy_n(buf.r.data() + chunks_.begin[k], t.count[k], ws.gathered.data() + n);
      n += t.count[k];
    }
    return ws.gathered.data();
  };
  if (so.type != ScaleEstimator::StudentT || t.total == 0)
    return std::max(estimateScale(t.total ? gather() : nullptr, t.total, so, ws.scratch, t.sigma), so.min_sigma);
  const double start = (std::isfinite(t.sigma) && t.sigma > 0.f) ? static_cast<double>(t.sigma)
                                                                  : studentTScaleStart(gather(), t.total, ws.scratch);
  const float sigma = iterateStudentTScale(t.total, start, so, [&](float inv_sigma) {
    // The pass at the starting scale was formed by evaluate when it was given that scale.
    const bool reuse = t.fused_inv > 0 && inv_sigma == t.fused_inv;
    t.fused_inv = 0.f;
    if (!reuse) {
      chunks_.run([&](int k) {
        chunk_sum_[k] = studentTScalePass(buf.r.data() + chunks_.begin[k], t.count[k], inv_sigma, so.nu);
      });
    }
    const std::vector<double>& sums = reuse ? t.scale_pass : chunk_sum_;
    double total = 0;
    for (int k = 0; k < chunks_.count; ++k) total += sums[k];
    return total;
  });
  return std::max(sigma, so.min_sigma);
}

void AlignmentProblem::estimateJointScale(TermState& t) {
  Workspace& ws = lease_->get();
  BivariateScaleOptions o;
  o.nu = t.spec.scale.nu;
  o.tolerance = t.spec.scale.tolerance;
  o.min_sigma_i = t.spec.scale.min_sigma;
  o.min_informative_z = t.spec.min_informative_sigma;
  const ResidualBuffer& b0 = *t.buf;
  const ResidualBuffer& b1 = *t.buf2;
  BivariateScale start = t.joint;
  if (!start.valid() || !(t.sigma > 0)) {
    // First linearisation of the level: a robust start from the gathered residuals.
    // The residuals gathered from the chunks: every photometric row, and the depth rows of the
    // pairs that have one (not NaN).
    ws.gathered.resize(t.total);
    ws.gathered2.resize(t.total);
    std::size_t n = 0, nz = 0;
    for (int k = 0; k < chunks_.count; ++k) {
      std::copy_n(b0.r.data() + chunks_.begin[k], t.count[k], ws.gathered.data() + n);
      const float* z = b1.r.data() + chunks_.begin[k];
      for (std::size_t i = 0; i < t.count[k]; ++i)
        if (z[i] == z[i]) ws.gathered2[nz++] = z[i];
      n += t.count[k];
    }
    const bool depth = t.joint.depth;
    start = bivariateScaleStart(ws.gathered.data(), n, ws.gathered2.data(), nz, o, ws.scratch);
    if (!depth) start.depth = false;
  }
  ws.sums4.assign(4 * static_cast<std::size_t>(chunks_.count), 0.0);
  t.joint = iterateBivariateScale(t.total, start, o, [&](const Whitening& W, double* out) {
    chunks_.run([&](int k) {
      const std::size_t b = chunks_.begin[k];
      bivariateScalePass(b0.r.data() + b, b1.r.data() + b, t.count[k], W, o.nu, &ws.sums4[4 * k]);
    });
    out[0] = out[1] = out[2] = out[3] = 0;
    for (int k = 0; k < chunks_.count; ++k)  // fixed order: deterministic
      for (int a = 0; a < 4; ++a) out[a] += ws.sums4[4 * k + a];
  });
  t.sigma = static_cast<float>(std::sqrt(t.joint.ii));
  t.sigma2 = t.joint.depth ? static_cast<float>(std::sqrt(t.joint.zz)) : -1.f;
}

NormalEquations AlignmentProblem::linearize() {
  NormalEquations ne;
  bool first = true;
  for (TermState& t : terms_) {
    t.reference_count = t.total;
    if (!t.active || t.total < t.spec.min_residuals) continue;
    if (t.twoRows()) {
      if (t.total == 0) continue;
      estimateJointScale(t);
      const Whitening W = whitening(discountDepth(t.joint, t.spec.row2_information));
      const ResidualBuffer& b0 = *t.buf;
      const ResidualBuffer& b1 = *t.buf2;
      parts_.assign(static_cast<std::size_t>(chunks_.count), NormalEquations());
      chunks_.run([&](int k) {
        const std::size_t b = chunks_.begin[k];
        const float* JI[6] = {b0.j[0].data() + b, b0.j[1].data() + b, b0.j[2].data() + b,
                              b0.j[3].data() + b, b0.j[4].data() + b, b0.j[5].data() + b};
        const float* JZ[6] = {b1.j[0].data() + b, b1.j[1].data() + b, b1.j[2].data() + b,
                              b1.j[3].data() + b, b1.j[4].data() + b, b1.j[5].data() + b};
        const float* i1 = estimatesBrightness() && &t == &terms_.front() ? b0.i1.data() + b : nullptr;
        accumulateBivariate(b0.r.data() + b, JI, b1.r.data() + b, JZ, t.count[k], W, t.spec.scale.nu,
                            t.spec.term_weight, parts_[k], i1);
      });
      NormalEquations part;
      for (int k = 0; k < chunks_.count; ++k) part += parts_[k];  // fixed order: deterministic
      part.symmetrize();
      if (first) {
        ne = part;
        first = false;
      } else {
        ne += part;
      }
      continue;
    }
    t.sigma = estimateSigma(t);
    if (t.sigma < t.spec.min_informative_sigma) {
      // No information (see TermSpec::min_informative_sigma): dropped for the rest of this
      // alignment.
      t.active = false;
      t.total = 0;
      t.buf->count = 0;
      std::fill(t.count.begin(), t.count.end(), 0);
      std::fill(t.cost.begin(), t.cost.end(), 0.0);
      continue;
    }
    const bool brightness = estimatesBrightness() && &t == &terms_.front();
    NormalEquations part = accumulateChunks(*t.buf, chunks_, t.count.data(), t.sigma, t.spec.weight,
                                            t.spec.term_weight, parts_, brightness);
    if (first) {
      ne = part;
      first = false;
    } else {
      ne += part;
    }
  }
  if (estimatesBrightness()) {
    // Eliminate (da, db): the exact Schur complement, so that the pose step is that of the
    // full 8x8 system and the solver, prior, damping, degeneracy test and covariance keep
    // working on 6x6 (see AlignOptions::brightness).
    const Eigen::Matrix2d& A = ne.H_aa;
    const double sep = A(0, 0) > 0 && A(1, 1) > 0 ? 1.0 - A(0, 1) * A(0, 1) / (A(0, 0) * A(1, 1)) : 0.0;
    if (!(sep >= kMinBrightnessSeparation) || !ne.H_pa.allFinite() || !ne.b_a.allFinite()) {
      dropBrightness(BrightnessStatus::IllConditioned);
    } else {
      H_pa_ = ne.H_pa;
      H_aa_inv_ = A.inverse();
      b_a_ = ne.b_a;
      const Eigen::Matrix<double, 6, 2> K = H_pa_ * H_aa_inv_;
      ne.H -= K * H_pa_.transpose();
      ne.H = (0.5 * (ne.H + ne.H.transpose())).eval();
      ne.b -= K * b_a_;
    }
  }
  return ne;
}

double AlignmentProblem::dataCost() const {
  double total = 0;
  for (const TermState& t : terms_) {
    if (!t.active || t.total == 0) continue;
    double c = 0;
    for (int k = 0; k < chunks_.count; ++k) c += t.cost[k];
    total += c * static_cast<double>(t.reference_count) / static_cast<double>(t.total);
  }
  return total;
}

void AlignmentProblem::setPendingStep(const Eigen::Matrix<double, 6, 1>& delta) {
  for (int a = 0; a < 6; ++a) pending_[a] = static_cast<float>(delta(a));
}

Eigen::Matrix<double, 6, 6> AlignmentProblem::scoreCovariance(int radius) {
  std::vector<ScoreTerm> scores;
  Workspace& ws = lease_->get();
  for (const TermState& t : terms_) {
    if (!t.active || t.total < t.spec.min_residuals) continue;
    if (t.twoRows()) {
      if (!t.joint.valid()) continue;
      // The score of a pair, w J^T Sigma^-1 r, as the scores of its two rows with precomputed
      // weights (residuals_joint.hpp); after an unevaluated step, at r + J delta.
      const Whitening W = whitening(discountDepth(t.joint, t.spec.row2_information));
      const std::size_t cap = t.buf->r.size();
      ws.score_i.resize(cap);
      ws.score_z.resize(cap);
      const bool shifted = std::any_of(std::begin(pending_), std::end(pending_), [](float x) { return x != 0.f; });
      chunks_.run([&](int k) {
        const std::size_t b = chunks_.begin[k], n = t.count[k];
        const float* rI = t.buf->r.data() + b;
        const float* rZ = t.buf2->r.data() + b;
        float* gI = ws.score_i.data() + b;
        float* gZ = ws.score_z.data() + b;
        if (shifted) {
          // gI, gZ first hold the shifted residuals, then their weights (element-wise in place).
          for (std::size_t i = 0; i < n; ++i) {
            float a = rI[i], c = rZ[i];
            for (int d = 0; d < 6; ++d) {
              a += t.buf->j[d][b + i] * pending_[d];
              c += t.buf2->j[d][b + i] * pending_[d];
            }
            gI[i] = a;
            gZ[i] = c;
          }
          bivariateScoreWeights(gI, gZ, n, W, t.spec.scale.nu, t.spec.term_weight, gI, gZ);
        } else {
          bivariateScoreWeights(rI, rZ, n, W, t.spec.scale.nu, t.spec.term_weight, gI, gZ);
        }
      });
      ScoreTerm si{t.buf, t.count.data(), 1.f, RobustWeight{WeightFunction::L2, 0.f}, 1.0};
      si.weighted = ws.score_i.data();
      scores.push_back(si);
      if (W.dof > 1) {
        ScoreTerm sz = si;
        sz.buf = t.buf2;
        sz.weighted = ws.score_z.data();
        scores.push_back(sz);
      }
      continue;
    }
    scores.push_back({t.buf, t.count.data(), t.sigma, t.spec.weight, t.spec.term_weight});
  }
  return densevo::scoreCovariance(*ctx_.ref, ctx_.cur_intensity->width(), ctx_.cur_intensity->height(), chunks_,
                                  scores, pending_, radius, lease_->get().covariance);
}

double AlignmentProblem::stepPixels(const SE3d& T, const Eigen::Matrix<double, 6, 1>& delta) const {
  // dp = R (v + w x P), d(u, v) = f (dp_xy / p_z - p_xy dp_z / p_z^2), on an evenly spaced
  // sample of the reference points.
  constexpr std::size_t kSamples = 64;
  const ReferencePoints& pts = *ctx_.ref;
  const std::size_t n = pts.size();
  if (n == 0) return 0.0;
  const std::size_t stride = std::max<std::size_t>(1, n / kSamples);
  const Eigen::Matrix3d R = T.rotationMatrix();
  const Eigen::Vector3d t = T.translation();
  const Eigen::Vector3d v = delta.head<3>(), w = delta.tail<3>();
  double worst = 0.0;
  for (std::size_t i = stride / 2; i < n; i += stride) {
    const Eigen::Vector3d P(pts.x[i], pts.y[i], pts.z[i]);
    const Eigen::Vector3d p = R * P + t;
    if (!(p.z() > 1e-6)) continue;
    const Eigen::Vector3d dp = R * (v + w.cross(P));
    const double iz = 1.0 / p.z();
    const double du = ctx_.fx * (dp.x() - p.x() * dp.z() * iz) * iz;
    const double dv = ctx_.fy * (dp.y() - p.y() * dp.z() * iz) * iz;
    worst = std::max(worst, std::sqrt(du * du + dv * dv));
  }
  return worst;
}

double AlignmentProblem::inlierRatio(float threshold) const {
  const TermState& t = terms_.front();
  if (t.total == 0) return 0.0;
  std::size_t agree = 0;
  for (int k = 0; k < chunks_.count; ++k) {
    const std::size_t e = chunks_.begin[k] + t.count[k];
    for (std::size_t i = chunks_.begin[k]; i < e; ++i) agree += std::abs(t.buf->r[i]) < threshold ? 1 : 0;
  }
  return static_cast<double>(agree) / static_cast<double>(t.total);
}

}  // namespace densevo
