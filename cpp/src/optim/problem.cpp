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

/// The 1/sigma of the first pass of iterateStudentTScale started at `sigma` (0 when the
/// estimator is not the t iteration).
float firstScaleInv(float sigma, const ScaleOptions& so) {
  if (so.type != ScaleEstimator::StudentT) return 0.f;
  return static_cast<float>(1.0 / std::max(static_cast<double>(sigma), static_cast<double>(so.min_sigma)));
}

}  // namespace

std::vector<TermSpec> registeredTerms(const AlignOptions& o) {
  std::vector<TermSpec> terms;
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
  std::vector<ResidualBuffer> bufs;  // one per term
  std::vector<float> scratch, gathered;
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
  if (ws.bufs.size() < specs.size()) ws.bufs.resize(specs.size());
  chunks_.threads = opt_.threads;
  chunk_sum_.assign(chunks_.count, 0.0);
  for (std::size_t i = 0; i < specs.size(); ++i) {
    TermState t;
    t.spec = std::move(specs[i]);
    if (!t.spec.term) bad("terms[" + std::to_string(i) + "]: expected a residual term");
    t.spec.weight.validate();
    // The Student-t scale and weight describe one distribution: use the weight's nu.
    if (t.spec.weight.type == WeightFunction::StudentT) t.spec.scale.nu = t.spec.weight.param;
    t.buf = &ws.bufs[i];
    t.buf->count = 0;
    t.count.assign(chunks_.count, 0);
    t.cost.assign(chunks_.count, 0.0);
    t.scale_pass.assign(chunks_.count, 0.0);
    terms_.push_back(std::move(t));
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
  const PinholeCamera cam = ref_.levelCamera(l);
  // Pixel selection of level l. Box-filter downsampling halves the noise of the intensity
  // gradient at every level while edges keep their gradient, so the threshold, set against the
  // noise at full resolution, is halved per level: the same share of noise-only pixels is
  // selected everywhere, and coarse levels keep the weak gradients that widen the basin of
  // convergence.
  ctx_.ref = &ref_.referencePoints(l, SelectionParams{std::ldexp(opt_.min_gradient, -l), depth});
  ctx_.cur_intensity = &cur_.intensityGradient(l);
  ctx_.cur_depth = depth ? &cur_.depthGradient(l) : nullptr;
  ctx_.fx = static_cast<float>(cam.fx());
  ctx_.fy = static_cast<float>(cam.fy());
  ctx_.cx = static_cast<float>(cam.cx());
  ctx_.cy = static_cast<float>(cam.cy());
  ctx_.min_depth = std::max(cur_.options().min_depth, 1e-3f);
  const std::size_t n = ctx_.ref->size();
  for (TermState& t : terms_)
    if (t.active) t.buf->reserve(n);
  chunks_.split(n);
}

void AlignmentProblem::resetScales() {
  for (TermState& t : terms_) t.sigma = -1.f;
}

// ---- Passes ------------------------------------------------------------------------------------

void AlignmentProblem::evaluate(const SE3d& T, bool frozen) {
  const Eigen::Matrix3f R = T.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = T.translation().cast<float>();
  std::fill(std::begin(pending_), std::end(pending_), 0.f);
  for (TermState& term : terms_)
    term.fused_inv = frozen && term.sigma > 0 ? firstScaleInv(term.sigma, term.spec.scale) : 0.f;
  chunks_.run([&](int k) {
    const std::size_t b = chunks_.begin[k];
    for (TermState& term : terms_) {
      if (!term.active) continue;
      ResidualBuffer& buf = *term.buf;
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

NormalEquations AlignmentProblem::linearize() {
  NormalEquations ne;
  bool first = true;
  for (TermState& t : terms_) {
    t.reference_count = t.total;
    if (!t.active || t.total < t.spec.min_residuals) continue;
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
    NormalEquations part =
        accumulateChunks(*t.buf, chunks_, t.count.data(), t.sigma, t.spec.weight, t.spec.term_weight, parts_);
    if (first) {
      ne = part;
      first = false;
    } else {
      ne += part;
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
  for (const TermState& t : terms_) {
    if (!t.active || t.total < t.spec.min_residuals) continue;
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
