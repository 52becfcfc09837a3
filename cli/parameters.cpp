#include "parameters.hpp"

#include <map>

namespace fabmap::cli {

void ParameterOptions::addTo(CLI::App& c) {
  auto* g = c.add_option_group("model parameters", "override the model file's defaults");
  g->add_option("--p-true-positive", pTruePositive, "detector D_t = p(z=1|e=1) [0.39]");
  g->add_option("--p-false-positive", pFalsePositive, "detector D_f = p(z=1|e=0) [0]");
  g->add_option("--place-prior", placePrior, "initial p(e=1): marginal or corrected [marginal]")
      ->check(CLI::IsMember({"marginal", "corrected"}));
  g->add_option("--new-place", newPlace, "new-place likelihood: sampling or mean-field [sampling]")
      ->check(CLI::IsMember({"sampling", "mean-field"}));
  g->add_option("--samples", samples, "n_s: sampling-set places used, 0 = all [0]");
  g->add_option("--samples-seed", samplesSeed, "seed drawing the n_s sampling-set places [1]");
  g->add_option("--p-new", pNew, "prior probability of a new place [0.9]");
  g->add_option("--motion-weight", motionWeight,
                "share of the mapped-place prior following the motion model [0.5]");
  g->add_option("--neighbour-bias", neighbourBias,
                "share of a place's belief moving to its temporal neighbours [0.5]");
  g->add_option("--loop-threshold", loopThreshold,
                "posterior needed to close a loop without verification (with it: see "
                "--verify-gate-threshold) [0.99]");
  g->add_option("--exclude-recent", excludeRecent,
                "a robot's places of its last N observations cannot close loops [10]");
  g->add_option("--method", method, "likelihood: dense, full (exact sparse) or bailout [full]")
      ->check(CLI::IsMember({"dense", "full", "bailout"}));
  g->add_option("--epsilon", epsilon, "bail-out: P(dropping the best hypothesis) [1e-5]");
  g->add_option("--margin", margin, "bail-out: C, keep hypotheses that may end within C nats [15]");
  g->add_option("--bound", bound, "bail-out: bennett, hoeffding or auto [auto]")
      ->check(CLI::IsMember({"bennett", "hoeffding", "auto"}));
  g->add_flag("--always-race", alwaysRaceFlag,
              "bail-out: race even where the exact path is cheaper");
  g->add_flag("--no-leader-cut", noLeaderCutFlag,
              "bail-out: without the cut against the exact score of a place finished at each "
              "check (Bennett's two-hypothesis cut alone)");
  g->add_flag("--race-by-volume", raceByVolumeFlag,
              "bail-out: race whenever the query's postings could pay for it, without learning "
              "from the map's races whether they do");
  g->add_option("--order", order,
                "bail-out feature order: information-gain or random [information-gain]")
      ->check(CLI::IsMember({"information-gain", "random"}));
  g->add_option("--verify", verify,
                "geometric verification of loop closures: fundamental, homography or off "
                "[fundamental]")
      ->check(CLI::IsMember({"fundamental", "homography", "off"}));
  g->add_option(
      "--min-inliers", minInliers,
      "verification: RANSAC inliers a loop closure needs [the model's; 16 since session 23]");
  g->add_option("--verify-top", verifyTop,
                "verification: candidates tried, best posterior first [the model's; 10 since "
                "session 27]");
  g->add_option("--verify-gate", verifyGate,
                "verification: the posterior that must reach --verify-gate-threshold before the "
                "candidates are checked: revisit (every eligible place's, summed) or candidates "
                "(theirs, as models trained before it) [revisit]")
      ->check(CLI::IsMember({"revisit", "candidates"}));
  g->add_option("--verify-gate-threshold", gateThreshold,
                "verification: the candidates are checked when the gate's posterior (see "
                "--verify-gate) reaches this, and a passing one closes the loop (0..1; 0 = "
                "--loop-threshold, not 'always': for that give a tiny value, e.g. 1e-12) [the "
                "model's; 0.001 since session 27]");
  g->add_option("--ransac-threshold", ransacThreshold,
                "verification: RANSAC inlier distance, pixels [3]");
  g->add_option("--consistent-min-inliers", consistentMinInliers,
                "verification: inliers a candidate needs when it continues a loop closure of "
                "the robot's last --consistent-steps observations, 0 = no allowance [the model's; "
                "10 since session 30]");
  g->add_option("--max-false-alarms", maxFalseAlarms,
                "verification: a fresh loop closure also needs more inliers than chance gives "
                "its correspondences, at this many expected false alarms (a contrario); 0 = no "
                "such bar [the model's; 0.001 since session 23]");
  g->add_option("--consistent-max-false-alarms", consistentMaxFalseAlarms,
                "verification: the chance bar of a loop closure that continues the robot's "
                "previous one (its --consistent-min-inliers raised to it), at this many expected "
                "false alarms; 0 = --consistent-min-inliers alone [1]");
  g->add_option("--consistent-steps", consistentSteps,
                "verification: how many observations back, and places away, a candidate "
                "continues a loop closure [3]");
  g->add_option("--second-words", secondWords,
                "verification: correspondences also through each feature's second-nearest word "
                "(features carry it since session 24): on or off [the model's; on since session "
                "24]")
      ->transform(CLI::IsMember(std::map<std::string, bool>{{"on", true}, {"off", false}}));
  g->add_option("--tight-fit-factor", tightFitFactor,
                "verification: a model whose inliers fit well within --ransac-threshold may "
                "pass with fewer of them, at this factor of the check's expected false alarms "
                "(0..1; 0 = no such pass) [the model's; 0.001 since session 25]");
  g->add_option("--signature-ratio", signatureRatio,
                "verification: where both images' features carry descriptor signatures, pair "
                "each feature with the other image's nearest by signature when it is nearer than "
                "this ratio times the next (0..1; 0 = by words) [the model's; 0.6 since session "
                "26]");
  g->add_option("--near-past", nearPast,
                "verification: candidates among the places of the robot's last N observations "
                "are checked by words alone, not signatures (0..256; 0 = none) [the model's; 30 "
                "since session 26]");
  g->add_option("--best-of-passing", bestOfPassing,
                "verification: check every candidate of --verify-top and close with the passing "
                "one least likely by chance, not the first: on or off [the model's; on since "
                "session 26]")
      ->transform(CLI::IsMember(std::map<std::string, bool>{{"on", true}, {"off", false}}));
  g->add_option("--mutual-signatures", mutualSignatures,
                "verification: keep a signature correspondence only when no other feature of the "
                "query is nearer to its stored feature (a cross-check): on or off [the model's; "
                "on since session 30]")
      ->transform(CLI::IsMember(std::map<std::string, bool>{{"on", true}, {"off", false}}));
}

ModelParameters ParameterOptions::applyTo(ModelParameters p) const {
  ParameterOverrides overrides = *this;
  if (alwaysRaceFlag) overrides.alwaysRace = true;
  if (raceByVolumeFlag) overrides.learnWhenToRace = false;
  if (noLeaderCutFlag) overrides.exactLeaderCut = false;
  return overrides.applyTo(p);
}

}  // namespace fabmap::cli
