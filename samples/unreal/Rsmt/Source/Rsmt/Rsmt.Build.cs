using UnrealBuildTool;

public class Rsmt : ModuleRules
{
	public Rsmt(ReadOnlyTargetRules Target) : base(Target)
	{
		PCHUsage = PCHUsageMode.UseExplicitOrSharedPCHs;
		// rsmt.hpp reports errors as exceptions unless RSMT_NO_EXCEPTIONS; Unreal builds without
		// exceptions, so the plugin uses rsmt::Result.
		PublicDefinitions.Add("RSMT_NO_EXCEPTIONS=1");
		PublicDependencyModuleNames.AddRange(new string[] { "Core", "CoreUObject", "Engine", "AnimGraphRuntime", "DeveloperSettings", "RsmtLibrary" });
		PrivateDependencyModuleNames.AddRange(new string[] { "Projects" });
	}
}
