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

}  // namespace
}  // namespace fabmap
