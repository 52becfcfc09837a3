#include "fabmap/model_io.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cstring>
#include <fstream>
#include <sstream>

#include "model.pb.h"

namespace fabmap {

namespace {

constexpr char kMagic[8] = {'F', 'A', 'B', 'M', 'A', 'P', 'M', 'D'};
constexpr std::uint32_t kEnvelopeVersion = 1;
constexpr std::size_t kHeaderSize = 32;

void putU64(std::string& out, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
}
void putU32(std::string& out, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
}
std::uint64_t getLE(const char* p, int bytes) {
  std::uint64_t v = 0;
  for (int i = 0; i < bytes; ++i)
    v |= static_cast<std::uint64_t>(static_cast<unsigned char>(p[i])) << (8 * i);
  return v;
}

proto::Model toProto(const Model& model) {
  proto::Model m;
  m.set_format_version(proto::FORMAT_VERSION_CURRENT);
  m.set_description(model.description);
  if (model.vocabulary) {
    const Vocabulary& v = *model.vocabulary;
    auto* pv = m.mutable_vocabulary();
    pv->set_detector(toString(v.features().type));
    pv->set_size(v.size());
    pv->set_dimension(static_cast<std::uint32_t>(v.dimension()));
    pv->set_quantizer(toString(v.quantizer()));
    pv->set_max_image_size(static_cast<std::uint32_t>(v.features().maxImageSize));
    pv->set_max_features(static_cast<std::uint32_t>(v.features().maxFeatures));
    pv->set_verification_contrast(v.features().verificationContrast);
    pv->set_verification_below(static_cast<std::uint32_t>(v.features().verificationBelow));
    cv::Mat c = v.centers().isContinuous() ? v.centers() : v.centers().clone();
    pv->set_centers(std::string(reinterpret_cast<const char*>(c.data), c.total() * sizeof(float)));
  }
  auto* t = m.mutable_tree();
  t->set_vocabulary_size(model.tree.size());
  t->set_root(model.tree.root);
  *t->mutable_parent() = {model.tree.parent.begin(), model.tree.parent.end()};
  *t->mutable_marginal() = {model.tree.marginal.begin(), model.tree.marginal.end()};
  *t->mutable_given_parent_0() = {model.tree.givenParent0.begin(), model.tree.givenParent0.end()};
  *t->mutable_given_parent_1() = {model.tree.givenParent1.begin(), model.tree.givenParent1.end()};
  t->set_training_observations(model.tree.trainingObservations);
  t->set_smoothing(model.tree.smoothing);
  for (const auto& z : model.samplingSet)
    *m.add_sampling_set()->mutable_words() = {z.begin(), z.end()};
  auto* p = m.mutable_parameters();
  const auto& mp = model.parameters;
  p->set_p_true_positive(mp.detector.truePositive);
  p->set_p_false_positive(mp.detector.falsePositive);
  p->set_place_prior(toString(mp.placePrior));
  p->set_new_place(toString(mp.filter.newPlace));
  p->set_p_new(mp.filter.pNew);
  p->set_motion_weight(mp.filter.motionWeight);
  p->set_neighbour_bias(mp.filter.neighbourBias);
  p->set_loop_threshold(mp.filter.loopThreshold);
  p->set_exclude_recent(mp.filter.excludeRecent);
  p->set_samples(mp.filter.samples);
  p->set_samples_seed(mp.filter.samplesSeed);
  p->set_method(toString(mp.filter.method));
  p->set_bailout_epsilon(mp.filter.bailout.epsilon);
  p->set_bailout_margin(mp.filter.bailout.margin);
  p->set_bailout_bound(toString(mp.filter.bailout.policy));
  p->set_bailout_order(toString(mp.filter.bailout.order));
  p->set_verify(toString(mp.verification.model));
  p->set_min_inliers(mp.verification.minInliers);
  p->set_verify_top(mp.verification.top);
  p->set_ransac_threshold(mp.verification.ransacThreshold);
  p->set_consistent_min_inliers(mp.verification.consistentMinInliers);
  p->set_consistent_steps(mp.verification.consistentSteps);
  p->set_max_false_alarms(mp.verification.maxFalseAlarms);
  p->set_consistent_max_false_alarms(mp.verification.consistentMaxFalseAlarms);
  if (mp.verification.gate != VerificationGate::Candidates)
    p->set_verify_gate(toString(mp.verification.gate));
  p->set_second_words(mp.verification.secondWords);
  p->set_tight_fit_factor(mp.verification.tightFitFactor);
  p->set_signature_ratio(mp.verification.signatureRatio);
  p->set_near_past(mp.verification.nearPast);
  p->set_best_of_passing(mp.verification.bestOfPassing);
  p->set_mutual_signatures(mp.verification.mutualSignatures);
  p->set_gate_threshold(mp.verification.gateThreshold);
  return m;
}

Model fromProto(const proto::Model& m, const std::string& where) {
  if (m.format_version() != proto::FORMAT_VERSION_CURRENT) {
    throw Error(fmt::format("{}: model format version {} is not the version this build reads ({})",
                            where, static_cast<int>(m.format_version()),
                            static_cast<int>(proto::FORMAT_VERSION_CURRENT)));
  }
  Model model;
  model.description = m.description();
  const auto& t = m.tree();
  model.tree.root = t.root();
  model.tree.parent.assign(t.parent().begin(), t.parent().end());
  model.tree.marginal.assign(t.marginal().begin(), t.marginal().end());
  model.tree.givenParent0.assign(t.given_parent_0().begin(), t.given_parent_0().end());
  model.tree.givenParent1.assign(t.given_parent_1().begin(), t.given_parent_1().end());
  model.tree.trainingObservations = t.training_observations();
  model.tree.smoothing = t.smoothing();
  if (t.vocabulary_size() != model.tree.parent.size()) {
    throw Error(fmt::format("{}: tree says V = {} but has {} words", where, t.vocabulary_size(),
                            model.tree.parent.size()));
  }
  try {
    model.tree.validate();
  } catch (const Error& e) {
    throw Error(fmt::format("{}: {}", where, e.what()));
  }
  const std::uint32_t v = model.tree.size();
  if (m.has_vocabulary()) {
    const auto& pv = m.vocabulary();
    if (pv.size() != v) {
      throw Error(fmt::format("{}: vocabulary has {} words but the tree {}", where, pv.size(), v));
    }
    if (pv.centers().size() !=
        static_cast<std::size_t>(pv.size()) * pv.dimension() * sizeof(float)) {
      throw Error(fmt::format("{}: vocabulary centres have {} bytes, expected {} x {} floats",
                              where, pv.centers().size(), pv.size(), pv.dimension()));
    }
    if (!pv.has_max_features()) {
      throw Error(fmt::format(
          "{}: the model's vocabulary does not record its feature count (--max-features): it "
          "was written by an older fabmap, whose later images were quantized with 1500 features "
          "whatever the training used. Retrain it: fabmap train --images DIR --out MODEL "
          "[--max-features N]",
          where));
    }
    FeatureOptions features;
    try {
      features = storedFeatureOptions(pv.detector(), pv.max_features(), pv.max_image_size(),
                                      pv.verification_contrast(), pv.verification_below());
    } catch (const Error& e) {
      throw Error(fmt::format("{}: {}", where, e.what()));
    }
    cv::Mat centers(static_cast<int>(pv.size()), static_cast<int>(pv.dimension()), CV_32F);
    std::memcpy(centers.data, pv.centers().data(), pv.centers().size());
    model.vocabulary.emplace(features, centers, parseQuantizer(pv.quantizer()));
  }
  model.samplingSet.reserve(m.sampling_set_size());
  for (int i = 0; i < m.sampling_set_size(); ++i) {
    Observation z(m.sampling_set(i).words().begin(), m.sampling_set(i).words().end());
    validateObservation(z, v, fmt::format("{}: sampling-set observation {}", where, i));
    model.samplingSet.push_back(std::move(z));
  }
  const auto& p = m.parameters();
  auto& mp = model.parameters;
  mp.detector.truePositive = p.p_true_positive();
  mp.detector.falsePositive = p.p_false_positive();
  mp.placePrior = parsePlacePrior(p.place_prior());
  mp.filter.newPlace = parseNewPlaceMethod(p.new_place());
  mp.filter.pNew = p.p_new();
  mp.filter.motionWeight = p.motion_weight();
  mp.filter.neighbourBias = p.neighbour_bias();
  mp.filter.loopThreshold = p.loop_threshold();
  mp.filter.excludeRecent = p.exclude_recent();
  mp.filter.samples = p.samples();
  mp.filter.samplesSeed = p.samples_seed();
  mp.filter.method = parseLikelihoodMethod(p.method());
  mp.filter.bailout.epsilon = p.bailout_epsilon();
  mp.filter.bailout.margin = p.bailout_margin();
  mp.filter.bailout.policy = parseBoundPolicy(p.bailout_bound());
  mp.filter.bailout.order = parseFeatureOrder(p.bailout_order());
  if (!p.verify().empty()) {
    mp.verification.model = parseVerificationModel(p.verify());
    mp.verification.minInliers = p.min_inliers();
    mp.verification.top = p.verify_top();
    mp.verification.ransacThreshold = p.ransac_threshold();
  }
  // A model written before temporal consistency existed has none (0, 0): the maps made with
  // it keep replaying to the answers they stored (retrain, or set it in the configuration).
  mp.verification.consistentMinInliers = p.consistent_min_inliers();
  mp.verification.consistentSteps = p.consistent_steps();
  mp.verification.maxFalseAlarms = p.max_false_alarms();
  mp.verification.consistentMaxFalseAlarms = p.consistent_max_false_alarms();
  mp.verification.gate = p.verify_gate().empty() ? VerificationGate::Candidates
                                                 : parseVerificationGate(p.verify_gate());
  mp.verification.secondWords = p.second_words();
  mp.verification.tightFitFactor = p.tight_fit_factor();
  mp.verification.signatureRatio = p.signature_ratio();
  mp.verification.nearPast = p.near_past();
  mp.verification.bestOfPassing = p.best_of_passing();
  mp.verification.mutualSignatures = p.mutual_signatures();
  mp.verification.gateThreshold = p.gate_threshold();
  try {
    mp.detector.validate();
    mp.filter.validate();
    mp.verification.validate();
  } catch (const Error& e) {
    throw Error(fmt::format("{}: {}", where, e.what()));
  }
  return model;
}

}  // namespace

ModelParameters ParameterOverrides::applyTo(ModelParameters p) const {
  if (pTruePositive) p.detector.truePositive = *pTruePositive;
  if (pFalsePositive) p.detector.falsePositive = *pFalsePositive;
  if (placePrior) p.placePrior = parsePlacePrior(*placePrior);
  if (newPlace) p.filter.newPlace = parseNewPlaceMethod(*newPlace);
  if (samples) p.filter.samples = *samples;
  if (samplesSeed) p.filter.samplesSeed = *samplesSeed;
  if (pNew) p.filter.pNew = *pNew;
  if (motionWeight) p.filter.motionWeight = *motionWeight;
  if (neighbourBias) p.filter.neighbourBias = *neighbourBias;
  if (loopThreshold) p.filter.loopThreshold = *loopThreshold;
  if (excludeRecent) p.filter.excludeRecent = *excludeRecent;
  if (method) p.filter.method = parseLikelihoodMethod(*method);
  if (epsilon) p.filter.bailout.epsilon = *epsilon;
  if (margin) p.filter.bailout.margin = *margin;
  if (bound) p.filter.bailout.policy = parseBoundPolicy(*bound);
  if (order) p.filter.bailout.order = parseFeatureOrder(*order);
  if (alwaysRace) p.filter.bailout.alwaysRace = *alwaysRace;
  if (learnWhenToRace) p.filter.bailout.learnWhenToRace = *learnWhenToRace;
  if (exactLeaderCut) p.filter.bailout.exactLeaderCut = *exactLeaderCut;
  if (verify) p.verification.model = parseVerificationModel(*verify);
  if (minInliers) p.verification.minInliers = *minInliers;
  if (verifyTop) p.verification.top = *verifyTop;
  if (ransacThreshold) p.verification.ransacThreshold = *ransacThreshold;
  if (consistentMinInliers) p.verification.consistentMinInliers = *consistentMinInliers;
  if (consistentSteps) p.verification.consistentSteps = *consistentSteps;
  if (maxFalseAlarms) p.verification.maxFalseAlarms = *maxFalseAlarms;
  if (consistentMaxFalseAlarms) p.verification.consistentMaxFalseAlarms = *consistentMaxFalseAlarms;
  if (verifyGate) p.verification.gate = parseVerificationGate(*verifyGate);
  if (secondWords) p.verification.secondWords = *secondWords;
  if (tightFitFactor) p.verification.tightFitFactor = *tightFitFactor;
  if (signatureRatio) p.verification.signatureRatio = *signatureRatio;
  if (nearPast) p.verification.nearPast = *nearPast;
  if (bestOfPassing) p.verification.bestOfPassing = *bestOfPassing;
  if (mutualSignatures) p.verification.mutualSignatures = *mutualSignatures;
  if (gateThreshold) p.verification.gateThreshold = *gateThreshold;
  p.detector.validate();
  p.filter.validate();
  p.verification.validate();
  return p;
}

std::uint64_t fnv1a64(const void* data, std::size_t size) {
  const auto* p = static_cast<const unsigned char*>(data);
  std::uint64_t h = 1469598103934665603ull;
  for (std::size_t i = 0; i < size; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}

std::string serializeModel(const Model& model) {
  std::string payload;
  if (!toProto(model).SerializeToString(&payload)) throw Error("cannot serialize the model");
  return payload;
}

Model parseModel(std::string_view payload, const std::string& where) {
  proto::Model m;
  if (!m.ParseFromArray(payload.data(), static_cast<int>(payload.size()))) {
    throw Error(fmt::format("{}: the payload is not a valid model record", where));
  }
  return fromProto(m, where);
}

std::uint64_t modelId(const Model& model) {
  const std::string payload = serializeModel(model);
  return fnv1a64(payload.data(), payload.size());
}

std::string formatModelId(std::uint64_t id) {
  return fmt::format("{:016x}", id);
}

void saveModel(const Model& model, const std::filesystem::path& path) {
  const std::string payload = serializeModel(model);
  std::string header(kMagic, sizeof kMagic);
  putU32(header, kEnvelopeVersion);
  putU32(header, 0);
  putU64(header, payload.size());
  putU64(header, fnv1a64(payload.data(), payload.size()));
  const std::filesystem::path tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw Error(fmt::format("cannot write model file '{}'", tmp.string()));
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    out.write(payload.data(), static_cast<std::streamsize>(payload.size()));
    out.flush();
    if (!out) throw Error(fmt::format("failed writing model file '{}'", tmp.string()));
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec)
    throw Error(
        fmt::format("cannot move '{}' to '{}': {}", tmp.string(), path.string(), ec.message()));
}

Model loadModel(const std::filesystem::path& path) {
  const std::string where = fmt::format("model file '{}'", path.string());
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(fmt::format("cannot open {}: no such file or not readable", where));
  std::stringstream buffer;
  buffer << in.rdbuf();
  const std::string bytes = buffer.str();
  if (bytes.size() < kHeaderSize || std::memcmp(bytes.data(), kMagic, sizeof kMagic) != 0) {
    throw Error(
        fmt::format("{} is not a fabmap model (no FABMAPMD header: was it written by "
                    "'fabmap train'?)",
                    where));
  }
  const auto version = static_cast<std::uint32_t>(getLE(bytes.data() + 8, 4));
  if (version != kEnvelopeVersion) {
    throw Error(fmt::format("{} has envelope version {}; this build reads version {}", where,
                            version, kEnvelopeVersion));
  }
  const std::uint64_t length = getLE(bytes.data() + 16, 8);
  const std::uint64_t checksum = getLE(bytes.data() + 24, 8);
  if (bytes.size() - kHeaderSize != length) {
    throw Error(
        fmt::format("{} is truncated or padded: the header announces {} payload bytes, "
                    "the file has {}",
                    where, length, bytes.size() - kHeaderSize));
  }
  const char* payload = bytes.data() + kHeaderSize;
  if (fnv1a64(payload, length) != checksum) {
    throw Error(fmt::format("{} is corrupted: its checksum does not match its contents", where));
  }
  return parseModel(std::string_view(payload, length), where);
}

}  // namespace fabmap
