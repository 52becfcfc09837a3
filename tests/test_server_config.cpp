// The server's configuration file: the verification settings it sets over the model's own, and a
// misspelt key refused with its name.

#include <gtest/gtest.h>

#include <string>

#include "fabmap/server_config.hpp"

namespace fabmap {
namespace {

TEST(ServerConfig, VerificationSettingsOverrideTheModelsAndAMisspeltOneIsRefused) {
  const ServerConfig c = parseServerConfig(
      "domain: 5\ndatabase: db\nverification: {mutual_signatures: false, best_of_passing: false, "
      "consistent_min_inliers: 10, signature_ratio: 0.5}\n",
      "server.yaml");
  ASSERT_TRUE(c.parameters.mutualSignatures.has_value());
  EXPECT_FALSE(*c.parameters.mutualSignatures);
  ASSERT_TRUE(c.parameters.bestOfPassing.has_value());
  EXPECT_FALSE(*c.parameters.bestOfPassing);
  ASSERT_TRUE(c.parameters.consistentMinInliers.has_value());
  EXPECT_EQ(*c.parameters.consistentMinInliers, 10u);
  ASSERT_TRUE(c.parameters.signatureRatio.has_value());
  EXPECT_EQ(*c.parameters.signatureRatio, 0.5);

  // Unset: the model's own value stands.
  const ServerConfig none = parseServerConfig("domain: 5\ndatabase: db\n", "server.yaml");
  EXPECT_FALSE(none.parameters.mutualSignatures.has_value());
  EXPECT_FALSE(none.parameters.consistentMinInliers.has_value());

  try {
    parseServerConfig("domain: 5\ndatabase: db\nverification: {mutual_signature: true}\n",
                      "server.yaml");
    ADD_FAILURE() << "a misspelt key was accepted";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("verification.mutual_signature"), std::string::npos)
        << e.what();
  }
}

// The bail-out's exact-leader cut can be turned off from the configuration, over the model's
// parameters; unset, the model's (on) stands.
TEST(ServerConfig, TheExactLeaderCutCanBeTurnedOff) {
  const ServerConfig c = parseServerConfig(
      "domain: 5\ndatabase: db\nbailout: {margin: 15, exact_leader_cut: false}\n", "server.yaml");
  ASSERT_TRUE(c.parameters.exactLeaderCut.has_value());
  EXPECT_FALSE(*c.parameters.exactLeaderCut);
  ModelParameters p;
  EXPECT_TRUE(p.filter.bailout.exactLeaderCut);
  EXPECT_FALSE(c.parameters.applyTo(p).filter.bailout.exactLeaderCut);
  const ServerConfig none = parseServerConfig("domain: 5\ndatabase: db\n", "server.yaml");
  EXPECT_FALSE(none.parameters.exactLeaderCut.has_value());
  EXPECT_TRUE(none.parameters.applyTo(p).filter.bailout.exactLeaderCut);
}

}  // namespace
}  // namespace fabmap
